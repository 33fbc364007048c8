"""Paper Fig. 8 in sim-to-sim: the Δq and Δq̇ policies tracking the sprint in native MuJoCo with latency
and observation noise, next to the same policies in MJX.

The paper compares Δq (its Δp) and Δq̇ (Δv) on the real robot: Δq oscillates the knee during the sprint's
sharp turns, Δq̇ tracks it smoothly. Our stand-in for the real robot is native MuJoCo (vqloco.sim2sim: every
collision on, MuJoCo's default solver, 1 ms steps, PD at the physics rate) with 20 ms action latency,
observation noise at legged_gym's scale and the paper's randomization. The two policies of the
action-space study (experiments/action_space.py, same runs) are exported (vqloco export) and run through
the NumPy runtime for ``trials`` episodes of ``sprint_turns`` each. Measured per action space and simulator:
success (no fall over the recorded horizon), joint RMSE, and the front-left knee's power above 5 Hz in the
turn windows (action_space.knee_oscillation).

    python experiments/sim2sim_action_space.py --budget small --out out/sim2sim_action_space

Writes ``sim2sim_action_space.png`` (success and knee power, native vs MJX), ``sim2sim_knee.png`` (the knee
in native MuJoCo, reference vs each space), ``sim2sim_action_space_metrics.csv`` and ``results.json``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

if __package__ in (None, ""):
  sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments import action_space, common, rollout as study_rollout  # noqa: E402
from vqloco import robot as robot_lib  # noqa: E402
from vqloco.deploy import load_exported  # noqa: E402
from vqloco.export import export_policy  # noqa: E402
from vqloco.sim2sim import metrics, native, rollout  # noqa: E402
from vqloco.training import evaluate, imitation, policy_io  # noqa: E402

STUDY = "sim2sim_action_space"
LATENCY_S = 0.02
OBS_NOISE = 1.0


def native_config(seed: int = 0) -> native.NativeConfig:
  """The study's native setting: 20 ms latency, noise 1, the paper's randomization."""
  return native.NativeConfig(latency_s=LATENCY_S, obs_noise=OBS_NOISE, randomization=True, seed=seed)


def native_trajectory(run_dir: Path, export_dir: Path, clip: Any, budget: common.Budget) -> tuple[Any, float]:
  """(``trials`` native episodes of the clip as an experiments.rollout.Trajectory, control step s)."""
  exported = load_exported(export_dir)
  policy = policy_io.load_policy(run_dir)
  dt = exported.spec.control_dt
  max_steps = None if budget.sprint_seconds is None else int(round(budget.sprint_seconds / dt))
  record, refs = rollout.run_clips(exported, native_config(), [clip.name] * budget.trials, max_steps=max_steps)
  library = imitation.make_library([clip], robot_lib.make_robot())
  env = evaluate.make_eval_env(library, policy.run.env, randomization=False)
  t = record.action.shape[0]
  steps = np.full(budget.trials, min(refs[0].steps, t))
  result = metrics.score_clips(env, record, np.zeros(budget.trials, np.int64), steps, policy.nets.num_codes)
  k = np.arange(t)[:, None]
  alive = k < result.length[None, :]
  joints, r = env.physics.robot.joint_qpos_adr, env.physics.robot.root_qpos_adr
  ref = refs[0]
  traj = study_rollout.Trajectory(
      time_s=np.broadcast_to(k * dt, alive.shape), joint_pos=record.qpos[:t, :, joints],
      ref_joint_pos=np.broadcast_to(ref.joint_pos[:t, 0][:, None], (t, budget.trials, 12)),
      root_pos=record.qpos[:t, :, r : r + 3], ref_root_pos=np.broadcast_to(ref.root_pos[:t, 0][:, None], (t, budget.trials, 3)),
      reward=np.zeros(alive.shape), gait=np.broadcast_to(ref.gait[:t, None], alive.shape), alive=alive,
      fell=(k == result.length[None, :] - 1) & ~result.success[None, :])
  return traj, dt


def plot_comparison(metrics_rows: dict[str, dict[str, dict[str, float]]], path: Path) -> Path:
  """Success and knee >5 Hz power per action space, MJX and native side by side."""
  fig, (top, bottom) = common.figure_axes(2, 1, size=(5.5, 2.6))
  spaces = list(metrics_rows)
  x = np.arange(len(spaces))
  for i, (sim, hatch) in enumerate((("mjx", ""), ("native", "//"))):
    colors = [action_space.SPACES[s][1] for s in spaces]
    top.bar(x + (i - 0.5) * 0.38, [metrics_rows[s][sim]["success_rate"] for s in spaces], 0.36, color=colors,
            hatch=hatch, edgecolor="black", label=sim)
    bottom.bar(x + (i - 0.5) * 0.38, [metrics_rows[s][sim]["knee_hf_power_sim"] for s in spaces], 0.36,
               color=colors, hatch=hatch, edgecolor="black", label=sim)
  for ax in (top, bottom):
    ax.set_xticks(x, spaces)
  top.set_ylim(0, 1)
  top.set_ylabel("success rate")
  bottom.set_ylabel("FL knee power > 5 Hz (rad²)")
  top.legend(fontsize=7)
  top.set_title(f"Sprint, MJX vs native MuJoCo ({LATENCY_S * 1000:.0f} ms latency, noise {OBS_NOISE:g}) (cf. Fig. 8)")
  return common.save_figure(fig, path)


def plot_knee(trajs: dict[str, Any], windows, path: Path) -> Path:
  """The FL knee in native MuJoCo: reference and mean ± std per action space, turn windows dashed."""
  fig, ax = common.figure_axes(1, 1, size=(8.0, 2.6))
  knee = study_rollout.joint_indices(("FL_knee_joint",))[0]
  first = next(iter(trajs.values()))
  t = first.time_s[:, 0]
  ax.plot(t, first.ref_joint_pos[:, 0, knee], color="tab:red", label="reference")
  for label, traj in trajs.items():
    common.plot_band(ax, t, study_rollout.mask_dead(traj.joint_pos[:, :, knee], traj.alive).T,
                     action_space.SPACES[label][1], f"{label}, native", style="-")
  for start, end in windows:
    for x in (start, end):
      if x <= t[-1]:
        ax.axvline(x, color="black", linestyle="--", linewidth=0.8)
  ax.set_xlabel("clip time (s)")
  ax.set_ylabel("FL knee (rad)")
  ax.legend(fontsize=7)
  return common.save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the study (module docstring); returns the results dict."""
  args = common.make_parser(__doc__.splitlines()[0]).parse_args(argv)
  budget, out, root = common.budget_of(args.budget), common.output_dir(args), common.runs_dir(args)
  runs = action_space.train_spaces(budget, root)
  clip = common.clip_by_name(common.run_clips(runs[next(iter(action_space.SPACES))]), action_space.CLIP)
  windows = study_rollout.turn_windows(clip)
  trajs, rows, table = {}, {}, []
  for label, run in runs.items():
    export_dir = out / "exports" / action_space.SPACES[label][0]
    export_policy(run, export_dir)
    rows[label] = {}
    mjx_traj, dt = action_space.record(run, clip, budget)
    trajs[label], _ = native_trajectory(run, export_dir, clip, budget)
    for sim, traj in (("mjx", mjx_traj), ("native", trajs[label])):
      rows[label][sim] = {**action_space.tracking(traj), **action_space.knee_oscillation(traj, windows, dt)}
      table.append({"action_space": action_space.SPACES[label][0], "simulator": sim, **rows[label][sim]})
  figure = plot_comparison(rows, out / f"{STUDY}.png")
  knee = plot_knee(trajs, windows, out / "sim2sim_knee.png")
  common.write_csv(out / f"{STUDY}_metrics.csv", table)
  payload = {"figures": [figure.name, knee.name], "clip": action_space.CLIP, "clip_duration_s": clip.duration,
             "turn_windows_s": [list(w) for w in windows],
             "recorded_s": len(next(iter(trajs.values())).alive) * dt,
             "native": {"latency_s": LATENCY_S, "obs_noise": OBS_NOISE, "randomization": True},
             "action_spaces": {action_space.SPACES[k][0]: v for k, v in rows.items()}}
  return common.finish(out, STUDY, budget, payload)


if __name__ == "__main__":
  main()
