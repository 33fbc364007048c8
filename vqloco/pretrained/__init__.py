"""The shipped pretrained skills: trained policies that load without training.

    skills = vqloco.pretrained.load("max")      # Skills(stage1=LoadedPolicy, stage2=... or None, record)
    action = skills.stage1(obs)                  # [..., 12] deterministic Δq̇ action (policy units)

and ``pretrained:max`` wherever a command takes a stage-1 run directory (``vqloco evaluate-imitation
pretrained:max --json out.json``, ``render``, ``record-demos``, ``train-gait --stage1``).

A skill set is a folder ``vqloco/pretrained/<name>/`` holding

* ``stage1/``: a policy-only run directory (vqloco.training.policy_io): ``config.json`` (the run's config),
  ``clips.npz`` (the clips it trained on) and ``policy.npz`` (parameters and observation normaliser);
* ``stage2/`` once a stage-2 policy is shipped over it;
* ``record.json``: where the policy came from (run, iteration, env steps, CPU hours) and its evaluation at
  shipping time under the evaluation protocol (vqloco.training.evaluate), which
  ``tests/test_pretrained.py`` checks the shipped files still reproduce.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vqloco import paths
from vqloco.training import checkpoint, gait, policy_io

RECORD_FILE = "record.json"


@dataclasses.dataclass(frozen=True, eq=False)
class Skills:
  """A loaded skill set.

  Attributes:
    name: the skill set's name (``pretrained:<name>``).
    stage1: the stage-1 tracker (vqloco.training.policy_io.LoadedPolicy).
    stage2: the stage-2 context policy, or None when none is shipped.
    record: the skill set's ``record.json`` (provenance and recorded evaluation).
  """

  name: str
  stage1: policy_io.LoadedPolicy
  stage2: Any
  record: dict[str, Any]


def names() -> list[str]:
  """The shipped skill sets."""
  return paths.pretrained_names()


def skill_dir(name: str) -> Path:
  """The folder of skill set ``name``.

  Raises:
    FileNotFoundError: no such skill set.
  """
  return paths.resolve_run_dir(paths.PRETRAINED_PREFIX + name).parent


def read_record(name: str) -> dict[str, Any]:
  """The ``record.json`` of skill set ``name`` ({} when it has none)."""
  path = skill_dir(name) / RECORD_FILE
  return json.loads(path.read_text()) if path.is_file() else {}


def load(name: str) -> Skills:
  """Loads skill set ``name``: its stage-1 policy and, when shipped, its stage-2 policy.

  Raises:
    FileNotFoundError: no such skill set (the message lists the shipped ones).
  """
  stage1 = policy_io.load_policy(paths.PRETRAINED_PREFIX + name)
  stage2 = None
  stage2_dir = skill_dir(name) / "stage2"
  if (stage2_dir / checkpoint.RUN_CONFIG_FILE).is_file():
    stage2 = gait.load_gait_policy(stage2_dir)  # policy-only (write_stage2)
  return Skills(name=name, stage1=stage1, stage2=stage2, record=read_record(name))


def _write_policy_only(out_dir: Path, write: Any) -> Path:
  """``write(folder)`` into a fresh folder beside ``out_dir``, then renamed over it (atomic replace)."""
  out_dir.parent.mkdir(parents=True, exist_ok=True)
  tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}-", dir=out_dir.parent))
  tmp.chmod(0o755)  # mkdtemp makes it private
  try:
    write(tmp)
    if out_dir.exists():
      shutil.rmtree(out_dir)
    tmp.rename(out_dir)
  except BaseException:
    shutil.rmtree(tmp, ignore_errors=True)
    raise
  return out_dir


def write_stage1(
    run_dir: str | os.PathLike, out_dir: str | os.PathLike, *, step: int | None = None,
) -> Path:
  """Writes the policy-only stage-1 run directory of ``run_dir``'s latest (or ``step``) checkpoint to
  ``out_dir`` (replaced atomically: written beside it, then renamed).

  Raises:
    FileNotFoundError / ValueError: as vqloco.training.policy_io.load_policy.
  """
  run_dir = Path(run_dir)
  policy = policy_io.load_policy(run_dir, step)

  def write(folder: Path) -> None:
    shutil.copy2(run_dir / checkpoint.RUN_CONFIG_FILE, folder / checkpoint.RUN_CONFIG_FILE)
    shutil.copy2(run_dir / policy_io.CLIPS_FILE, folder / policy_io.CLIPS_FILE)
    policy_io.save_policy_file(policy, folder / policy_io.POLICY_FILE)

  return _write_policy_only(Path(out_dir), write)


def write_stage2(
    run_dir: str | os.PathLike, out_dir: str | os.PathLike, *, step: int | None = None,
    stage1_run_dir: str | None = None,
) -> Path:
  """Writes the policy-only stage-2 run directory (config.json + policy.npz with the frozen decoder) of
  ``run_dir``'s latest (or ``step``) checkpoint to ``out_dir`` (replaced atomically). ``stage1_run_dir``
  replaces the stage-1 run its config names (``stage1.run_dir``), e.g. by ``pretrained:NAME``.

  Raises:
    FileNotFoundError / ValueError: as vqloco.training.gait.load_gait_policy.
  """
  run_dir = Path(run_dir)
  policy = gait.load_gait_policy(run_dir, step)

  def write(folder: Path) -> None:
    config = json.loads((run_dir / checkpoint.RUN_CONFIG_FILE).read_text())
    if stage1_run_dir is not None:
      config["stage1"]["run_dir"] = stage1_run_dir
    (folder / checkpoint.RUN_CONFIG_FILE).write_text(json.dumps(config, indent=2) + "\n")
    gait.save_gait_policy_file(policy, folder / policy_io.POLICY_FILE)

  return _write_policy_only(Path(out_dir), write)


def trained_over(policy: Any, stage1: policy_io.LoadedPolicy) -> bool:
  """Whether stage-2 ``policy``'s frozen decoder (codebook, decoder, log-std, proprio statistics) is bitwise
  ``stage1``'s: the stage-2 run was trained over that stage-1 policy."""
  ours, theirs = jax.tree.leaves(policy.frozen), jax.tree.leaves(gait.frozen_from_policy(stage1))
  return len(ours) == len(theirs) and all(
      np.shape(x) == np.shape(y) and np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(ours, theirs))


def check_trained_over(policy: Any, stage1: policy_io.LoadedPolicy, where: str) -> None:
  """Raises ValueError unless :func:`trained_over` (``where`` names the stage-2 run in the message)."""
  if not trained_over(policy, stage1):
    raise ValueError(
        f"{where}: its frozen stage-1 decoder (stage 1 {policy.run.stage1['run_dir']!r}, step "
        f"{policy.run.stage1['step']}) is not that of the stage 1 it would ship with (step {stage1.step}); "
        f"train it with --stage1 over that stage 1")


def drop_stale_stage2(folder: str | os.PathLike, stage1: policy_io.LoadedPolicy) -> bool:
  """Removes skill-set ``folder``'s shipped stage 2 (``stage2/`` and ``export_stage2/``) when it was not
  trained over ``stage1`` (:func:`trained_over`): it would drive a decoder it was not trained with.
  Returns whether it removed one."""
  folder = Path(folder)
  stage2_dir = folder / "stage2"
  if not (stage2_dir / checkpoint.RUN_CONFIG_FILE).is_file():
    return False
  if trained_over(gait.load_gait_policy(stage2_dir), stage1):
    return False
  for stale in (stage2_dir, folder / "export_stage2"):
    shutil.rmtree(stale, ignore_errors=True)
  return True


def ship_stage2(
    run_dir: str | os.PathLike, name: str, *, step: int | None = None, provenance: dict[str, Any] | None = None,
    evaluation: dict[str, Any] | None = None, root: str | os.PathLike | None = None,
) -> Path:
  """Ships ``run_dir``'s latest (or ``step``) stage-2 policy into skill set ``name``, which must hold the
  stage-1 policy it was trained on (checked bitwise: :func:`check_trained_over`; the run may name it by a
  run directory, e.g. the training run shipped as that stage 1): writes ``<root>/<name>/stage2``
  (:func:`write_stage2`, its config naming ``pretrained:NAME`` as its stage 1) and adds
  ``"stage2": {"provenance", "evaluation"}`` (an evaluate_gait result without its per-cell grid) to its
  ``record.json``.

  Raises:
    FileNotFoundError: no shipped stage 1 of skill set ``name``.
    ValueError: the run was trained over another stage 1.
  """
  from vqloco import fileio  # noqa: PLC0415

  folder = Path(root or paths.pretrained_root()) / name
  record_path = folder / RECORD_FILE
  if not record_path.is_file() or not (folder / "stage1" / checkpoint.RUN_CONFIG_FILE).is_file():
    raise FileNotFoundError(f"{folder}: no shipped skill set {name!r} ({RECORD_FILE}); ship its stage 1 first")
  check_trained_over(gait.load_gait_policy(run_dir, step), policy_io.load_policy(folder / "stage1"),
                     str(run_dir))
  stage2 = write_stage2(run_dir, folder / "stage2", step=step, stage1_run_dir=paths.PRETRAINED_PREFIX + name)
  record = json.loads(record_path.read_text())
  entry: dict[str, Any] = {"provenance": provenance or {}}
  if evaluation is not None:
    entry["evaluation"] = {k: v for k, v in evaluation.items() if k != "grid"}
    if "nominal" in evaluation:
      entry["evaluation"]["nominal"] = {k: v for k, v in evaluation["nominal"].items() if k != "grid"}
  record["stage2"] = entry
  fileio.write_text_atomic(record_path, json.dumps(record, indent=2) + "\n")
  return stage2


CHECK_CLIPS = ("stand", "walk_circle", "dog_fast_run_02_004_ret")  # the record's re-checkable evaluation
CHECK_EPISODES = 4


def check_evaluation(run_dir: str | os.PathLike, clip_names: tuple[str, ...] = CHECK_CLIPS) -> dict[str, Any]:
  """The protocol's randomized evaluation (``CHECK_EPISODES`` per clip, seed 0) of the run's clips named
  ``clip_names`` (those it has): the numbers ``record.json`` keeps and ``tests/test_pretrained.py`` repeats."""
  from vqloco.training import evaluate, imitation  # noqa: PLC0415  (evaluation builds envs: heavy)

  clips = [c for c in imitation.read_run_clips(run_dir) if c.name in clip_names]
  if not clips:
    raise ValueError(f"{run_dir}: none of the check clips {list(clip_names)} is among its clips")
  result = evaluate.evaluate_imitation(run_dir, clips=clips, episodes=CHECK_EPISODES, randomization=(True,))
  return {c.name: {k: result[c.name]["randomization_on"][k] for k in ("normalized_return", "success_rate")}
          for c in clips}


def ship_stage1(
    run_dir: str | os.PathLike, name: str, *, step: int | None = None, provenance: dict[str, Any] | None = None,
    evaluation: dict[str, Any] | None = None, root: str | os.PathLike | None = None,
) -> Path:
  """Ships ``run_dir``'s latest (or ``step``) stage-1 policy as skill set ``name``: writes
  ``<root>/<name>/stage1`` (:func:`write_stage1`; root: the package's ``vqloco/pretrained``) and its
  ``record.json`` with ``provenance``, the protocol ``evaluation`` (an evaluate_imitation result; its
  ``randomized`` / ``nominal`` blocks and per-clip numbers are kept) and :func:`check_evaluation`. A shipped
  stage 2 that was not trained over the new stage 1 is removed with its ``record.json`` entry
  (:func:`drop_stale_stage2`): ship one trained over it (:func:`ship_stage2`)."""
  folder = Path(root or paths.pretrained_root()) / name
  stage1 = write_stage1(run_dir, folder / "stage1", step=step)
  drop_stale_stage2(folder, policy_io.load_policy(stage1))
  record: dict[str, Any] = {"name": name, "provenance": provenance or {},
                            "check": {"episodes": CHECK_EPISODES, "seed": 0, "clips": check_evaluation(stage1)}}
  if evaluation is not None:
    from vqloco.training import evaluate  # noqa: PLC0415

    clips = evaluation["meta"]["clips"]
    record["evaluation"] = evaluate.json_safe({
        **{k: evaluation[k] for k in ("randomized", "nominal", "jump_apex_error_m", "meta") if k in evaluation},
        "clips": {c: {"gait_class": evaluation[c]["gait_class"],
                      **{s: {k: evaluation[c][s][k] for k in ("normalized_return", "success_rate")}
                         for s in ("randomization_on", "randomization_off") if s in evaluation[c]}}
                  for c in clips},
    })
  from vqloco import fileio  # noqa: PLC0415

  fileio.write_text_atomic(folder / RECORD_FILE, json.dumps(record, indent=2) + "\n")
  return stage1
