"""Run folders checked for the state a command expects, before anything is computed or written.

* a **fresh** training run needs a folder that does not exist yet or holds no run: no ``config.json`` and
  none of the files a run writes after it (``checkpoints/``, ``metrics.csv``, ``summary.json``, ``tb/``);
  a lone ``clips.npz`` (a start killed before its ``config.json``, which is written last) is redone;
* a **resume** of a folder holding checkpoints or metrics but no ``config.json`` is refused rather than
  restarted over them (each checkpoint keeps a copy of the config that can be put back); the CLI's
  ``--resume`` also needs the folder to exist with its ``config.json`` (:func:`check_resumable`), where the
  library's ``resume=True`` starts a run in a folder that holds none;
* a **finished run to read** (evaluate, render, record demos, stage 2's ``--stage1``, stick) must exist,
  hold ``config.json`` of the expected kind (stage 1 ``train-imitation`` or stage 2 ``train-gait``) and at
  least one complete checkpoint.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from vqloco.validate import outputs

STAGE1, STAGE2 = "stage-1", "stage-2"
_COMMAND = {STAGE1: "train-imitation", STAGE2: "train-gait"}
_STAGE2_KIND = "gait_activation"  # vqloco.training.gait.RUN_KIND, the "kind" of a stage-2 config.json


def _names():
  """(config file name, names of what a run writes after it), from the modules that write them."""
  from vqloco.training import checkpoint, host_loop, metrics_log  # noqa: PLC0415  (JAX only when a run is checked)

  return checkpoint.RUN_CONFIG_FILE, (checkpoint.CHECKPOINTS_DIR, metrics_log.METRICS_CSV, host_loop.SUMMARY_FILE,
                                      metrics_log.TB_DIR)


def run_outputs_present(run_dir: Path) -> list[str]:
  """The files and folders a training run writes after its ``config.json`` that ``run_dir`` holds."""
  return [name for name in _names()[1] if (run_dir / name).exists()]


def check_training_run_dir(run_dir: str | os.PathLike, resume: bool, kind: str | None = None) -> Path:
  """Checks that a training run (of ``kind``, :data:`STAGE1` / :data:`STAGE2`, when given) may write
  ``run_dir`` (module docstring); returns it.

  ``resume=True`` continues the run in the folder, or starts one when the folder holds none (the library's
  "resume if there is something to resume"); the CLI's ``--resume`` adds :func:`check_resumable`.

  Raises:
    NotADirectoryError / PermissionError: not a folder, or not writable.
    FileExistsError: a fresh run into a folder holding a run (or the files of one).
    ValueError: a resume of a folder with run files but no ``config.json``, or of a run of the other kind.
  """
  run_dir = Path(run_dir)
  outputs.check_output_folder(run_dir, "run directory")
  config_name = _names()[0]
  has_config = (run_dir / config_name).is_file()
  present = run_outputs_present(run_dir) if run_dir.is_dir() else []
  if resume and not has_config and present:
    raise ValueError(f"cannot resume {run_dir}: it holds {present} but no {config_name}, so its config is unknown; "
                     f"copy one back from {run_dir}/checkpoints/<step>/config/config.json, or use a fresh --out")
  if not resume and has_config:
    raise FileExistsError(f"{run_dir} already holds a run: pass --resume to continue it, or a fresh --out")
  if not resume and present:
    raise FileExistsError(f"{run_dir} holds {present} of an earlier run but no {config_name}; choose a fresh "
                          "--out (nothing there was changed)")
  if resume and has_config and kind is not None:
    found = run_kind(_read_config(run_dir, "run directory"))
    if found != kind:
      raise ValueError(f"cannot resume {run_dir}: it holds a {found} ({_COMMAND[found]}) run, and "
                       f"{_COMMAND[kind]} continues {kind} runs")
  return run_dir


def _read_config(run_dir: Path, what: str) -> dict:
  config_path = run_dir / _names()[0]
  try:
    config = json.loads(config_path.read_text())
  except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
    raise ValueError(f"{what} {run_dir}: {config_path.name} is not readable JSON ({err})") from err
  if not isinstance(config, dict):
    raise ValueError(f"{what} {run_dir}: {config_path.name} is not a JSON object")
  return config


def check_resumable(run_dir: str | os.PathLike) -> Path:
  """Checks that ``run_dir`` holds a run to continue (the CLI's ``--resume``); returns it.

  Raises:
    FileNotFoundError: no such folder, or one without ``config.json``.
    NotADirectoryError: ``run_dir`` is a file.
  """
  run_dir = Path(run_dir)
  if run_dir.exists() and not run_dir.is_dir():
    raise NotADirectoryError(f"--resume: run directory {run_dir} is a file")
  if not run_dir.is_dir():
    raise FileNotFoundError(f"--resume: run directory {run_dir} does not exist, so there is nothing to resume "
                            "(drop --resume to start a new run there)")
  if not (run_dir / _names()[0]).is_file():
    raise FileNotFoundError(f"--resume: {run_dir} holds no run (no {_names()[0]}); drop --resume to start a new "
                            "run there")
  return run_dir


def run_kind(config: dict) -> str:
  """:data:`STAGE1` or :data:`STAGE2` for a run's ``config.json`` contents."""
  return STAGE2 if config.get("kind") == _STAGE2_KIND else STAGE1


def check_trained_run(run_dir: str | os.PathLike, kind: str, what: str = "run directory") -> Path:
  """Checks that ``run_dir`` (a path, or ``pretrained:NAME``: vqloco.paths.resolve_run_dir) is a ``kind`` run
  (:data:`STAGE1` / :data:`STAGE2`) with a complete checkpoint, or a policy-only run directory (the shipped
  skills' ``policy.npz``); returns its folder.

  Raises:
    FileNotFoundError: no such folder or pretrained name, no ``config.json``, or no complete checkpoint.
    NotADirectoryError: ``run_dir`` is a file.
    ValueError: an unreadable ``config.json`` or a run of the other kind.
  """
  from vqloco import paths  # noqa: PLC0415
  from vqloco.training import checkpoint, policy_io  # noqa: PLC0415

  run_dir = paths.resolve_run_dir(run_dir, "stage1" if kind == STAGE1 else "stage2")
  if run_dir.exists() and not run_dir.is_dir():
    raise NotADirectoryError(f"{what} {run_dir} is a file; expected a {_COMMAND[kind]} run folder")
  if not run_dir.is_dir():
    raise FileNotFoundError(f"{what} {run_dir} does not exist")
  if not (run_dir / checkpoint.RUN_CONFIG_FILE).is_file():
    raise FileNotFoundError(f"{what} {run_dir} has no {checkpoint.RUN_CONFIG_FILE}: not a {_COMMAND[kind]} run "
                            "folder")
  found = run_kind(_read_config(run_dir, what))
  if found != kind:
    raise ValueError(f"{what} {run_dir} is a {found} ({_COMMAND[found]}) run; expected a {kind} "
                     f"({_COMMAND[kind]}) run")
  if checkpoint.latest_step(run_dir) is None and not (run_dir / policy_io.POLICY_FILE).is_file():
    raise FileNotFoundError(f"{what} {run_dir} has no complete checkpoint yet (train it first, or resume it)")
  return run_dir
