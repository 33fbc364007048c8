"""``vqloco sim2sim DIR``: an exported policy in native MuJoCo next to the same policy in MJX, the gap.

Stage 1 (``--clip NAME``, default every clip): each clip from its first frame, scored as
``evaluate-imitation`` scores it (normalized return, success, joint RMSE, root error, stance slip, codes),
natively and in MJX, per clip and per gait (the clip's most frequent gait label). Stage 2 (``--stick PATH``, or
by default the Fig. 9 grid of ``evaluate-gait``): the same commands natively and in MJX, scored as
``evaluate-gait`` (velocity tracking per cell, heights per target, falls) or as ``stick`` (speed and height
errors). The MJX side is the run's JAX policy in its training env (randomization on when ``--randomization``;
the native side then draws the paper's ranges itself, with different draws).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Sequence

import jax
import numpy as np

from vqloco import fileio
from vqloco import robot as robot_lib
from vqloco.deploy import load_exported
from vqloco.sim2sim import metrics, rollout
from vqloco.sim2sim.native import NativeConfig
from vqloco.training import evaluate, gait_eval

SCALARS = ("normalized_return", "success_rate", "joint_rmse_rad", "root_pos_error_m", "stance_slip_m_s")


def source_run(exported: Any, run_dir: str | Path | None) -> Path:
  """The training run of an export (``run_dir``, else ``policy.json``'s source; either a path or
  ``pretrained:NAME``, as an export of a shipped skill records it), which the MJX side needs.

  Raises:
    FileNotFoundError: it is gone (the message says how to point at it).
  """
  from vqloco import paths  # noqa: PLC0415

  text = str(run_dir or exported.spec.sections["source"]["run_dir"])
  if text.startswith(paths.PRETRAINED_PREFIX):
    return paths.resolve_run_dir(text, f"stage{exported.spec.stage}")
  path = Path(text)
  if not (path / "config.json").is_file():
    raise FileNotFoundError(f"the source run {path} of {exported.directory} is missing; sim2sim scores the "
                            "native episodes with its env and runs its MJX policy (pass --run RUN_DIR)")
  return path


def per_gait(rows: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
  """Per gait class (evaluate.clip_gait_class): the native and MJX means of the scalars, and their gaps."""
  out: dict[str, dict[str, float]] = {}
  for gait in sorted({r["gait"] for r in rows.values()}):
    group = [r for r in rows.values() if r["gait"] == gait]
    entry: dict[str, float] = {"clips": len(group)}
    for side in ("native", "mjx"):
      for key in SCALARS:
        if all(side in r for r in group):
          entry[f"{side}_{key}"] = float(np.mean([r[side][key] for r in group]))
    if "mjx_normalized_return" in entry:
      entry["gap_normalized_return"] = entry["native_normalized_return"] - entry["mjx_normalized_return"]
      entry["gap_success_rate"] = entry["native_success_rate"] - entry["mjx_success_rate"]
    out[gait] = entry
  return out


def compare_clips(exported: Any, run_dir: Path, names: Sequence[str], config: NativeConfig, episodes: int,
                  with_mjx: bool) -> dict[str, Any]:
  """Stage 1: per clip native and MJX rows (evaluate's metrics), their gap, and the per-gait table."""
  from vqloco.training import imitation, policy_io  # noqa: PLC0415

  policy = policy_io.load_policy(run_dir)
  run_clips = {c.name: c for c in imitation.read_run_clips(run_dir)}
  unknown = [n for n in names if n not in run_clips]
  if unknown:
    raise ValueError(f"--clip {unknown}: not clips of {run_dir}; its clips are {sorted(run_clips)}")
  library = imitation.make_library([run_clips[n] for n in names], robot_lib.make_robot())
  count = episodes if config.randomization else 1
  clip_ids = np.repeat(np.arange(len(names)), count)
  record, refs = rollout.run_clips(exported, config, [names[i] for i in clip_ids])
  env = evaluate.make_eval_env(library, policy.run.env, randomization=False, friction=config.friction)
  steps = np.array([r.steps for r in refs])
  classes = [evaluate.clip_gait_class(library, i, env.dt) for i in range(len(names))]
  apexes = [evaluate.clip_jump_apex_steps(library, i, env.dt) for i in range(len(names))]
  native = evaluate.summarize(metrics.score_clips(env, record, clip_ids, steps, policy.nets.num_codes),
                              clip_ids, len(names), env.dt, apexes)
  mjx_rows = None
  if with_mjx:
    evaluator = evaluate.make_evaluator(library, policy.run.env, policy.nets, randomization=config.randomization,
                                        episodes=count, seed=config.seed, friction=config.friction,
                                        grounded_start=False)  # the native rollouts start at t = 0
    mjx_rows = evaluator(policy.params, policy.normalizer)
  rows = {}
  for i, name in enumerate(names):
    row: dict[str, Any] = {"gait": classes[i], "native": native[i]}
    if mjx_rows is not None:
      row["mjx"] = mjx_rows[i]
      row["gap"] = {k: native[i][k] - mjx_rows[i][k] for k in SCALARS}
    rows[name] = row
  blocks = {"native": evaluate.protocol_block(native, classes)}
  if mjx_rows is not None:
    blocks["mjx"] = evaluate.protocol_block(mjx_rows, classes)
  return {"clips": rows, "per_gait": per_gait(rows), "protocol": blocks, "mjx_step": policy.step}


def _stick_summary(rec: gait_eval.StepRecord, command: np.ndarray, dt: float) -> dict[str, Any]:
  alive = np.asarray(rec.alive)[:, 0]
  speed = np.linalg.norm(np.asarray(rec.velocity)[:, 0], axis=-1)
  mean = lambda x: float(np.mean(x[alive])) if alive.any() else None  # noqa: E731
  fell = np.nonzero(~alive)[0]
  return {"steps": int(len(alive)), "fell_at_s": float((fell[0] + 1) * dt) if len(fell) else None,
          "mean_speed_error": mean(np.abs(speed - command[:, 0, 1])),
          "mean_height_error": mean(np.abs(np.asarray(rec.height)[:, 0] - command[:, 0, 2])),
          "mean_context_reward": mean(np.asarray(rec.context_reward)[:, 0])}


def compare_commands(exported: Any, run_dir: Path, stick: str | None, config: NativeConfig,
                     with_mjx: bool) -> dict[str, Any]:
  """Stage 2: the stick command or the Fig. 9 grid, natively and in MJX."""
  from vqloco.commands import stick_rollout  # noqa: PLC0415
  from vqloco.training import gait  # noqa: PLC0415

  policy = gait.load_gait_policy(run_dir)
  dt = float(policy.run.env.pd.control_dt)
  grid_config = gait_eval.GaitEvalConfig()
  if stick is not None:
    commands = stick_rollout.resolve_command(stick).as_array()[:, None, :]
    headings, columns = commands[0, :, 0], None
  else:
    commands, headings, columns = gait_eval.build_commands(grid_config, dt)
  record = rollout.run_commands(exported, config, commands, headings)
  env = gait_eval.make_eval_env(policy, commands.shape[0])
  native = metrics.score_commands(env, record, commands)
  summarize = (lambda rec: _stick_summary(rec, commands, dt)) if columns is None else (
      lambda rec: gait_eval.summarize(rec, grid_config, columns, dt))
  out: dict[str, Any] = {"native": summarize(native), "mjx_step": policy.step}
  if with_mjx:
    mjx_env = gait_eval.make_eval_env(policy, commands.shape[0], randomization=True) if config.randomization else env
    run = gait_eval.make_command_rollout(policy, mjx_env, commands.shape[0])
    out["mjx"] = summarize(jax.device_get(run(commands, headings, jax.random.PRNGKey(config.seed))))
    keys = [k for k, v in out["native"].items() if isinstance(v, float) and isinstance(out["mjx"].get(k), float)]
    out["gap"] = {k: out["native"][k] - out["mjx"][k] for k in keys}
  return out


def run_sim2sim(export_dir: str | Path, *, clips: Sequence[str] | None = None, stick: str | None = None,
                config: NativeConfig | None = None, episodes: int = 4, backend: str = "numpy",
                with_mjx: bool = True, run_dir: str | Path | None = None,
                json_path: str | Path | None = None) -> dict[str, Any]:
  """Runs the exported policy natively (module docstring) and returns (and writes) the result.

  Raises:
    FileNotFoundError: missing export or source run; ValueError: options that do not fit the policy's stage.
  """
  config = config or NativeConfig()
  if episodes < 1:
    raise ValueError(f"--episodes must be >= 1, got {episodes}")
  exported = load_exported(export_dir, backend=backend, threads=1)
  run = source_run(exported, run_dir)
  if exported.spec.stage == 1:
    if stick is not None:
      raise ValueError(f"--stick needs a stage-2 export; {export_dir} holds a stage-1 policy (use --clip)")
    names = list(clips) if clips else exported.reference.names
    result = compare_clips(exported, run, names, config, episodes, with_mjx)
  else:
    if clips:
      raise ValueError(f"--clip needs a stage-1 export; {export_dir} holds a stage-2 policy (use --stick)")
    result = compare_commands(exported, run, stick, config, with_mjx)
  result["meta"] = {"export_dir": str(export_dir), "run_dir": str(run), "stage": exported.spec.stage,
                    "backend": backend, "native": dataclasses.asdict(config), "episodes": episodes}
  if json_path is not None:
    fileio.write_text_atomic(json_path, json.dumps(result, indent=2) + "\n")
  return result
