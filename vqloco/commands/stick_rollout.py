"""Roll a trained stage-2 policy along a stick command (paper Sec. III-C) and plot commanded vs achieved.

The command (vqloco.commands.stick: a scripted path or a marker file) gives one target per control step,
[T, 3] = (θᵈ rad, vᵈ m/s, hᵈ m); the env's targets are set to it before every step
(vqloco.envs.GaitActivationEnv.set_targets), randomization off, the deterministic policy (most likely code),
the robot starting at rest facing the first commanded direction. Written to ``out_dir``:

* ``stick_rollout.csv``: per step time s, commanded direction rad / speed m/s / height m, the commanded path
  cmd_x, cmd_y m (the commanded velocity integrated from the robot's start), achieved world velocity vx, vy
  m/s, speed m/s, velocity direction rad, root position x, y m, root height m, code index, alive (no fall
  yet);
* ``stick_rollout.png``: commanded vs achieved speed, velocity direction (unwrapped: no jumps between 0
  and 2π) and height over time, and the commanded vs achieved path from above;
* ``summary.json``: :func:`vqloco.training.gait_eval.stick_tracking_metrics` and the run's facts.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vqloco import fileio
from vqloco.commands import stick as stick_lib
from vqloco.training import gait as gait_lib
from vqloco.training import gait_eval
from vqloco.validate import outputs, run_dirs

PATH_ALIASES = {"stop_sit": "stop_and_sit"}
CSV_COLUMNS = ("time_s", "cmd_direction_rad", "cmd_speed", "cmd_height", "cmd_x", "cmd_y", "vx", "vy", "speed",
               "velocity_direction_rad", "x", "y", "height", "code_index", "alive")
DIRECTION_MIN_SPEED = 0.1  # m/s: the plot shows the achieved velocity direction only above this speed


def resolve_command(
    source: str | Path, config: stick_lib.StickConfig | None = None, force: bool = False
) -> stick_lib.StickCommand:
  """A StickCommand from a scripted path name (``square``, ``stop_sit`` / ``stop_and_sit``, ``run``,
  ``jump``) or a marker file (CSV ``t, x, y, z``, .npy or .npz; ``force`` accepts an implausible one)."""
  return stick_lib.load_stick_commands(PATH_ALIASES.get(str(source), source), config, force)


def rollout_stick(
    policy: gait_lib.LoadedGaitPolicy, command: stick_lib.StickCommand, seed: int = 0
) -> dict[str, np.ndarray]:
  """Runs ``policy`` along ``command``; returns the CSV columns (module docstring) as [T] arrays."""
  commands = command.as_array()[:, None, :]  # [T, 1, 3]
  env = gait_eval.make_eval_env(policy, commands.shape[0])
  if len(command) > 1 and abs(float(np.median(np.diff(command.time))) - env.dt) > 1e-6:
    raise ValueError(f"stick command step {np.median(np.diff(command.time))} s differs from the env's control "
                     f"step {env.dt} s")
  rollout = gait_eval.make_command_rollout(policy, env, commands.shape[0])
  rec = jax.tree.map(lambda x: np.asarray(x)[:, 0], jax.device_get(
      rollout(commands, commands[0, :, 0], jax.random.PRNGKey(seed))))
  cmd_path = commanded_path(command.direction, command.speed, env.dt, rec.position[0])
  return {
      "time_s": command.time - command.time[0], "cmd_direction_rad": command.direction,
      "cmd_speed": command.speed, "cmd_height": command.height, "cmd_x": cmd_path[:, 0], "cmd_y": cmd_path[:, 1],
      "vx": rec.velocity[:, 0], "vy": rec.velocity[:, 1], "speed": np.linalg.norm(rec.velocity, axis=-1),
      "velocity_direction_rad": np.mod(np.arctan2(rec.velocity[:, 1], rec.velocity[:, 0]), 2 * np.pi),
      "x": rec.position[:, 0], "y": rec.position[:, 1],
      "height": rec.height, "code_index": rec.code_index, "alive": rec.alive.astype(np.int32),
  }


def commanded_path(direction: np.ndarray, speed: np.ndarray, dt: float, start: np.ndarray) -> np.ndarray:
  """[T, 2] the path (m) a robot following the commanded velocity exactly would take from ``start`` [2]:
  position after each control step of ``dt`` s (the velocity of step t moves it during step t)."""
  step = speed[:, None] * np.stack([np.cos(direction), np.sin(direction)], axis=-1) * dt
  return np.asarray(start, np.float64)[None] + np.cumsum(step, axis=0)


def unwrapped_directions(commanded: np.ndarray, achieved: np.ndarray, speed: np.ndarray,
                         min_speed: float = DIRECTION_MIN_SPEED) -> tuple[np.ndarray, np.ndarray]:
  """(commanded [T], achieved [T]) directions in rad without 2π jumps, for plotting: the commanded one
  unwrapped (np.unwrap); the achieved one shifted by whole turns to lie within π of the commanded one, NaN
  where the robot moves slower than ``min_speed`` (its velocity direction is noise then)."""
  cmd = np.unwrap(commanded)
  got = achieved + 2 * np.pi * np.round((cmd - achieved) / (2 * np.pi))
  return cmd, np.where(speed >= min_speed, got, np.nan)


def fall_text(fell_at_s: float | None) -> str:
  """A rollout's fall for a report line: "no fall" or "fell at 9.8 s"."""
  return "no fall" if fell_at_s is None else f"fell at {float(fell_at_s):.1f} s"


def fall_point(columns: dict[str, np.ndarray]) -> tuple[float, float, float] | None:
  """(time s of the first step with ``alive`` 0, x m, y m where the robot last stood) of a rollout's first
  fall, or None without one. The position is the last alive step's: the fall's own row already holds the
  state the env reset to, the path's start, not where the robot fell."""
  fell = np.nonzero(columns["alive"] <= 0)[0]
  if not len(fell):
    return None
  last = max(int(fell[0]) - 1, 0)
  return float(columns["time_s"][fell[0]]), float(columns["x"][last]), float(columns["y"][last])


def write_csv(columns: dict[str, np.ndarray], path: str | Path) -> None:
  with fileio.atomic_writer(path, "w") as f:
    writer = csv.writer(f)
    writer.writerow(CSV_COLUMNS)
    for row in zip(*(columns[c] for c in CSV_COLUMNS)):
      writer.writerow([f"{x:.6g}" if isinstance(x, (float, np.floating)) else int(x) for x in row])


def plot_rollout(columns: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
  """Speed, velocity direction (unwrapped, :func:`unwrapped_directions`) and height over time, commanded
  (dashed) vs achieved (solid, until a fall), and the commanded vs achieved path from above."""
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  t, alive = columns["time_s"], columns["alive"] > 0
  fig = plt.figure(figsize=(13, 7))
  grid = fig.add_gridspec(3, 2, width_ratios=(1.6, 1.0))
  axes = [fig.add_subplot(grid[i, 0]) for i in range(3)]
  cmd_dir, got_dir = unwrapped_directions(columns["cmd_direction_rad"], columns["velocity_direction_rad"],
                                          columns["speed"])
  panels = ((columns["cmd_speed"], columns["speed"], "speed m/s"),
            (np.degrees(cmd_dir), np.degrees(got_dir), "direction deg (unwrapped)"),
            (columns["cmd_height"], columns["height"], "root height m"))
  for ax, (cmd, got, label) in zip(axes, panels):
    ax.plot(t, cmd, "k--", label="commanded")
    ax.plot(t, np.where(alive, got, np.nan), "C0", label="achieved (until a fall)")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)
  fall = fall_point(columns)
  if fall is not None:
    for ax in axes:
      ax.axvline(fall[0], color="r", alpha=0.5, label="fall")
  axes[0].legend(loc="upper right")
  axes[-1].set_xlabel("time s")
  axes[0].set_title(title)
  top = fig.add_subplot(grid[:, 1])
  top.plot(columns["cmd_x"], columns["cmd_y"], "k--", label="commanded")
  top.plot(np.where(alive, columns["x"], np.nan), np.where(alive, columns["y"], np.nan), "C0", label="achieved")
  top.plot(columns["x"][:1], columns["y"][:1], "go", label="start")
  if fall is not None:
    top.plot(fall[1], fall[2], "rx", markersize=10, label="fall")
  top.set_aspect("equal", adjustable="datalim")
  top.set_xlabel("x m")
  top.set_ylabel("y m")
  top.set_title("path from above")
  top.grid(alpha=0.3)
  top.legend(loc="best")
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=110, bbox_inches="tight")
  plt.close(fig)
  return path


def run_stick(
    run_dir: str | Path, source: str | Path, out_dir: str | Path, seed: int = 0, force: bool = False
) -> dict[str, Any]:
  """Loads the stage-2 run, follows the stick ``source`` and writes CSV + PNG to ``out_dir``. The stick
  command (``force``: accept an implausible marker file), the run and ``out_dir`` are checked first.

  Returns:
    ``{"csv", "png", "summary", "steps", "fell_at_s" (None if no fall), "mean_speed_error",
    "mean_height_error"}`` (errors over the alive steps, m/s and m) plus
    :func:`vqloco.training.gait_eval.stick_tracking_metrics` (``speed_error_m_s``, ``heading_error_deg``,
    ``stalled_s``, ``fell``); the summary is also written to ``out_dir/summary.json``.
  """
  out = outputs.check_output_folder(out_dir, "output folder")
  command = resolve_command(source, force=force)
  run_dirs.check_trained_run(run_dir, run_dirs.STAGE2)
  policy = gait_lib.load_gait_policy(run_dir)
  columns = rollout_stick(policy, command, seed)
  out.mkdir(parents=True, exist_ok=True)
  write_csv(columns, out / "stick_rollout.csv")
  png = plot_rollout(columns, out / "stick_rollout.png", f"stick: {Path(str(source)).name}")
  alive = columns["alive"] > 0
  fall = fall_point(columns)
  velocity = np.stack([columns["vx"], columns["vy"]], axis=-1)
  tracking = gait_eval.stick_tracking_metrics(columns["cmd_direction_rad"], columns["cmd_speed"], velocity, alive,
                                              policy.run.env.pd.control_dt)  # the command's step (rollout_stick)
  summary = {"csv": str(out / "stick_rollout.csv"), "png": str(png), "summary": str(out / "summary.json"),
             "run_dir": str(run_dir), "step": policy.step, "path": str(source), "steps": int(len(alive)),
             "fell_at_s": None if fall is None else fall[0],
             "mean_speed_error": tracking["speed_error_m_s"],
             "mean_height_error": float(np.mean(np.abs(columns["height"] - columns["cmd_height"])[alive]))
             if alive.any() else None, **tracking}
  fileio.write_text_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
  return summary
