"""Paper Figs. 7-8: the sprint with sharp turns under the Δq and Δq̇ action spaces.

Two policies train on the same clips (all built-in; Δq̇ is the main run, Δq the same with
``action_space = delta_q``) and play the built-in ``sprint_turns`` from its start in ``trials`` episodes with
domain randomization on (each its own seed). Measured per action space:

* Fig. 7: front-left knee, thigh and hip angles, reference vs mean ± std over the trials, with the turn
  windows (reference |yaw rate| > 1 rad/s for >= 0.3 s) between dashed lines;
* knee oscillation: power of the knee angle above 5 Hz (linear trend removed, Hann window) in each turn
  window the episode lived through, averaged over windows and trials, beside the reference's own;
* Fig. 8 (simulation half): success rate (the episode lasts the recorded horizon without a fall) and
  joint tracking accuracy (RMSE over all 12 joints, mean ± std over trials).

    python experiments/action_space.py --budget small --out out/action_space

Writes ``action_space_joints.png``, ``action_space_success.png``, ``action_space.csv`` (series),
``action_space_metrics.csv`` and ``results.json``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

if __package__ in (None, ""):
  sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments import common, rollout  # noqa: E402
from vqloco.training import policy_io  # noqa: E402

STUDY = "action_space"
CLIP = "sprint_turns"
# Δq's policy unit: the bundled config's Δq̇ unit (10 rad/s) over one control step, 10/30 rad.
DELTA_Q_SCALE = 1.0 / 3.0
SPACES = {"delta_qdot (paper Δv)": ("delta_qdot", "tab:blue"), "delta_q (paper Δp)": ("delta_q", "tab:green")}
CUTOFF_HZ = 5.0


def train_spaces(budget: common.Budget, root: Path) -> dict[str, Path]:
  """Run directory per action space (Δq̇: the main run)."""
  out = {}
  for label, (space, _) in SPACES.items():
    if space == "delta_qdot":
      out[label] = common.ensure_main_run(budget, root)
    else:
      spec = common.RunSpec(f"action_{space}", env={"action_space": space, "action_scale": DELTA_Q_SCALE})
      out[label] = common.ensure_run(spec, budget, root)
  return out


def record(run_dir: Path, clip: Any, budget: common.Budget) -> tuple[rollout.Trajectory, float]:
  """(``trials`` randomized episodes of the clip, control step s)."""
  policy = policy_io.load_policy(run_dir)
  recorder = rollout.make_recorder([clip], policy.run.env, policy.nets, randomization=True,
                                   max_seconds=budget.sprint_seconds)
  return recorder.record(policy, [0] * budget.trials, seed=0), recorder.env.dt


def knee_oscillation(traj: rollout.Trajectory, windows: Sequence[tuple[float, float]], dt: float) -> dict:
  """Mean >5 Hz power of the FL knee angle (sim and reference) over the turn windows trials lived
  through, rad², and how many (window, trial) pairs counted."""
  knee = rollout.joint_indices(("FL_knee_joint",))[0]
  sim, ref = [], []
  for b in range(traj.alive.shape[1]):
    t = traj.time_s[:, b]
    for start, end in windows:
      mask = (t >= start) & (t <= end)
      if mask.sum() < 4 or not traj.alive[mask, b].all():
        continue
      sim.append(rollout.high_frequency_power(traj.joint_pos[mask, b, knee], dt, CUTOFF_HZ))
      ref.append(rollout.high_frequency_power(traj.ref_joint_pos[mask, b, knee], dt, CUTOFF_HZ))
  mean = lambda v: float(np.mean(v)) if v else float("nan")  # noqa: E731
  return {"knee_hf_power_sim": mean(sim), "knee_hf_power_ref": mean(ref), "turn_windows_counted": len(sim)}


def tracking(traj: rollout.Trajectory) -> dict[str, float]:
  """Success rate (no fall in the recorded horizon) and all-joint RMSE per trial (mean, std), rad."""
  success = ~traj.fell.any(axis=0)
  rmse = [rollout.masked_rmse(traj.joint_pos[:, b], traj.ref_joint_pos[:, b], traj.alive[:, b])
          for b in range(traj.alive.shape[1])]
  return {"success_rate": float(np.mean(success)), "joint_rmse_rad": float(np.nanmean(rmse)),
          "joint_rmse_std_rad": float(np.nanstd(rmse)), "trials": int(success.size)}


def plot_joints(trajs: dict[str, rollout.Trajectory], windows, path: Path) -> tuple[Path, list[dict]]:
  """Fig. 7: FL knee, thigh, hip (top to bottom): reference red, one band per action space."""
  fig, axes = common.figure_axes(3, 1, size=(8.0, 2.4), squeeze=False, sharex=True)
  rows: list[dict[str, Any]] = []
  joints = rollout.joint_indices(("FL_knee_joint", "FL_thigh_joint", "FL_hip_joint"))
  for row, joint in enumerate(joints):
    ax = axes[row, 0]
    first = next(iter(trajs.values()))
    t = first.time_s[:, 0]
    ax.plot(t, first.ref_joint_pos[:, 0, joint], "-", color="tab:red", label="reference")
    for label, traj in trajs.items():
      sims = rollout.mask_dead(traj.joint_pos[:, :, joint], traj.alive).T
      mean, std = common.plot_band(ax, t, sims, SPACES[label][1], label, style="-")
      rows += [{"joint": rollout.robot_joint_name(joint), "action_space": SPACES[label][0],
                "time_s": float(a),
                "ref_rad": float(r), "sim_mean_rad": float(m), "sim_std_rad": float(s)}
               for a, r, m, s in zip(t, first.ref_joint_pos[:, 0, joint], mean, std)]
    for start, end in windows:
      for x in (start, end):
        if x <= t[-1]:
          ax.axvline(x, color="black", linestyle="--", linewidth=0.8)
    ax.set_ylabel(rollout.robot_joint_name(joint).replace("_joint", "") + " (rad)")
  axes[0, 0].legend(fontsize=7, loc="upper right")
  axes[-1, 0].set_xlabel("clip time (s)")
  axes[0, 0].set_title("Sprint with sharp turns, front left leg (cf. paper Fig. 7)")
  return common.save_figure(fig, path), rows


def plot_success(metrics: dict[str, dict[str, float]], path: Path) -> Path:
  """Fig. 8 (simulation): success rate and joint RMSE (± std over trials) per action space."""
  fig, (top, bottom) = common.figure_axes(2, 1, size=(5.0, 2.6))
  labels = list(metrics)
  colors = [SPACES[k][1] for k in labels]
  top.bar(labels, [metrics[k]["success_rate"] for k in labels], color=colors)
  top.set_ylim(0, 1)
  top.set_ylabel("success rate")
  bottom.bar(labels, [metrics[k]["joint_rmse_rad"] for k in labels],
             yerr=[metrics[k]["joint_rmse_std_rad"] for k in labels], color=colors, capsize=4)
  bottom.set_ylabel("joint RMSE (rad)")
  top.set_title("Sprint tracking in simulation (cf. paper Fig. 8)")
  return common.save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the study (see module docstring); returns the results dict."""
  args = common.make_parser(__doc__.splitlines()[0]).parse_args(argv)
  budget, out, root = common.budget_of(args.budget), common.output_dir(args), common.runs_dir(args)
  runs = train_spaces(budget, root)
  clip = common.clip_by_name(common.run_clips(runs[next(iter(SPACES))]), CLIP)
  windows = rollout.turn_windows(clip)
  trajs, metrics = {}, {}
  for label, run in runs.items():
    trajs[label], dt = record(run, clip, budget)
    metrics[label] = {**tracking(trajs[label]), **knee_oscillation(trajs[label], windows, dt)}
  joints_png, series = plot_joints(trajs, windows, out / f"{STUDY}_joints.png")
  success_png = plot_success(metrics, out / f"{STUDY}_success.png")
  common.write_csv(out / f"{STUDY}.csv", series)
  common.write_csv(out / f"{STUDY}_metrics.csv",
                   [{"action_space": SPACES[k][0], **m} for k, m in metrics.items()])
  payload = {"figures": [joints_png.name, success_png.name], "clip": CLIP, "clip_duration_s": clip.duration,
             "turn_windows_s": [list(w) for w in windows],
             "recorded_s": len(next(iter(trajs.values())).alive) * dt,
             "action_spaces": {SPACES[k][0]: m for k, m in metrics.items()}}
  return common.finish(out, STUDY, budget, payload)


if __name__ == "__main__":
  main()
