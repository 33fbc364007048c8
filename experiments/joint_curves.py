"""Paper Fig. 4: front-left leg joint angles (hip, thigh, knee), reference vs simulated, mean ± std over
trials, for a walk, a run and a jump clip.

The paper's three trials are on the real robot; here each trial is a simulated episode with domain
randomization on (friction, torque limits, pushes) and its own seed, and with the ``full`` budget trial i
uses training seed ``i mod 3`` too. Each clip is shown over a window starting 0.5 s before its first frame
of the gait.

    python experiments/joint_curves.py --budget small --out out/joint_curves

Writes ``joint_curves.png``, ``joint_curves.csv`` (time series: reference, trial mean and std per joint),
``joint_curves_metrics.csv`` and ``results.json`` (per clip: FL joint RMSE mean/std over trials in the
window, the fraction of trials alive through it).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

if __package__ in (None, ""):
  sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments import common, rollout  # noqa: E402
from vqloco.motion.clip import GAITS  # noqa: E402
from vqloco.training import policy_io  # noqa: E402

STUDY = "joint_curves"
DEFAULT_CLIPS = {"walk": "walk_straight", "run": "trot_straight", "jump": "jump_standing"}
WINDOW_S = 3.0


def record_trials(
    budget: common.Budget, root: Path, clips: Sequence[Any], window_end_s: float
) -> tuple[rollout.Recorder, list[rollout.Trajectory]]:
  """One randomized trajectory per trial (trial i: training seed i mod train_seeds, eval seed i)."""
  runs = [common.ensure_main_run(budget, root, seed=s) for s in range(budget.train_seeds)]
  policies = [policy_io.load_policy(r) for r in runs]
  seconds = window_end_s if budget.eval_seconds is None else min(window_end_s, budget.eval_seconds)
  recorder = rollout.make_recorder(clips, policies[0].run.env, policies[0].nets, randomization=True,
                                   max_seconds=seconds)
  ids = list(range(len(clips)))
  return recorder, [recorder.record(policies[i % len(policies)], ids, seed=i) for i in range(budget.seeds)]


def window_mask(traj: rollout.Trajectory, clip: int, window: tuple[float, float]) -> np.ndarray:
  """[T] recorded steps of env ``clip`` inside ``window``; all recorded steps when none is."""
  t = traj.time_s[:, clip]
  mask = (t >= window[0] - 1e-6) & (t < window[1])
  return mask if mask.any() else np.ones_like(mask)


def clip_metrics(trials: Sequence[rollout.Trajectory], clip: int, mask: np.ndarray) -> dict[str, float]:
  """FL joint RMSE per trial over the window's alive steps (mean, std) and the fraction alive at its end."""
  joints = rollout.joint_indices()
  rmse, alive = [], []
  for traj in trials:
    live = mask & traj.alive[:, clip]
    sim, ref = traj.joint_pos[:, clip, joints], traj.ref_joint_pos[:, clip, joints]
    rmse.append(rollout.masked_rmse(sim, ref, live))
    alive.append(bool(traj.alive[np.flatnonzero(mask)[-1], clip]) and not traj.fell[mask, clip].any())
  finite = [r for r in rmse if np.isfinite(r)]
  return {"fl_joint_rmse_rad": float(np.mean(finite)) if finite else float("nan"),
          "fl_joint_rmse_std_rad": float(np.std(finite)) if finite else float("nan"),
          "alive_fraction": float(np.mean(alive)), "trials": len(trials)}


def plot_joints(
    trials: Sequence[rollout.Trajectory], names: Sequence[tuple[str, str]], masks: Sequence[np.ndarray],
    path: Path,
) -> tuple[Path, list[dict[str, Any]]]:
  """One panel per clip (FL hip, thigh, knee); returns the figure and the plotted series as rows."""
  fig, axes = common.figure_axes(len(names), 1, size=(7.0, 2.6), squeeze=False)
  joints, rows = rollout.joint_indices(), []
  for c, ((gait, clip_name), mask) in enumerate(zip(names, masks)):
    ax = axes[c, 0]
    t = trials[0].time_s[mask, c]
    for j, (joint, color) in enumerate(zip(joints, common.JOINT_COLORS)):
      ref = trials[0].ref_joint_pos[mask, c, joint]
      sims = np.stack([rollout.mask_dead(tr.joint_pos[:, c, joint], tr.alive[:, c])[mask] for tr in trials])
      label = rollout.FRONT_LEFT[j].replace("FL_", "").replace("_joint", "")
      ax.plot(t, ref, "-", color=color, label=f"{label} ref")
      mean, std = common.plot_band(ax, t, sims, color, f"{label} sim")
      rows += [{"clip": clip_name, "gait": gait, "joint": rollout.FRONT_LEFT[j], "time_s": float(a),
                "ref_rad": float(b), "sim_mean_rad": float(m), "sim_std_rad": float(s)}
               for a, b, m, s in zip(t, ref, mean, std)]
    ax.set_title(f"{gait}: {clip_name} (front left leg)")
    ax.set_ylabel("angle (rad)")
  axes[-1, 0].set_xlabel("clip time (s)")
  axes[0, 0].legend(ncol=3, fontsize=7, loc="upper right")
  return common.save_figure(fig, path), rows


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the study (see module docstring); returns the results dict."""
  parser = common.make_parser(__doc__.splitlines()[0])
  for gait, name in DEFAULT_CLIPS.items():
    parser.add_argument(f"--{gait}-clip", default=name, help=f"built-in {gait} clip (default {name})")
  args = parser.parse_args(argv)
  budget, out, root = common.budget_of(args.budget), common.output_dir(args), common.runs_dir(args)
  main_clips = common.run_clips(common.ensure_main_run(budget, root))
  names = [(g, getattr(args, f"{g}_clip")) for g in DEFAULT_CLIPS]
  clips = [common.clip_by_name(main_clips, n) for _, n in names]
  windows = [rollout.gait_window(c, GAITS.index(g), WINDOW_S) for (g, _), c in zip(names, clips)]
  recorder, trials = record_trials(budget, root, clips, max(w[1] for w in windows))
  masks = [window_mask(trials[0], c, w) for c, w in enumerate(windows)]
  figure, series = plot_joints(trials, names, masks, out / f"{STUDY}.png")
  metrics = {g: {"clip": n, "window_s": [float(x) for x in w], **clip_metrics(trials, c, m)}
             for c, ((g, n), w, m) in enumerate(zip(names, windows, masks))}
  common.write_csv(out / f"{STUDY}.csv", series)
  common.write_csv(out / f"{STUDY}_metrics.csv", [{"gait": g, **m} for g, m in metrics.items()])
  payload = {"figures": [figure.name], "clips": metrics, "recorded_s": recorder.num_steps * recorder.env.dt}
  return common.finish(out, STUDY, budget, payload)


if __name__ == "__main__":
  main()
