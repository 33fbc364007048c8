"""Learning benchmark of stage 2 (issue 6 item 9): gait activation on top of a trained stage-1 run.

Given a stage-1 run directory, in one process:

1. ``record_demos``: the stage-1 tracker's (s^p, a) pairs on its own clips (``--demo-seconds`` per clip);
2. ``train_gait_activation`` for ``--minutes`` (default 30) with the default GaitTrainConfig plus ``--set``
   overrides;
3. ``evaluate_gait``: the paper's Fig. 9 grid (speed 0.5-3 m/s x direction 0-337.5 deg, randomization off),
   the root height per target height (sit / walk-run / jump separation) and the gait-switch times.

Writes to ``--out`` (default ``benchmarks/results/learn_gait``): ``fig9_velocity_tracking.png`` + ``grid.csv``,
``eval.json``, ``curve.csv`` + ``curve.png`` (learning curves against wall time), ``learn_gait.json`` and the
markdown table ``learn_gait.md``. Run directories go to ``--runs-dir`` (git-ignored ``benchmarks/runs/``).

  python benchmarks/learn_gait.py benchmarks/runs/learn_imitation/builtin --minutes 30
  python benchmarks/learn_gait.py STAGE1_RUN --minutes 1 --set num_envs=16 --set unroll_length=8
  python benchmarks/learn_gait.py STAGE1_RUN --iterations 20 --demo-seconds 2 --eval-seconds 1

On the shared 2-core dev machine (load ~7) compiling the MJX iteration alone took more than a minute, so
``--minutes 1`` ran a single iteration there; ``--iterations`` sets the amount of training directly.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import time
from pathlib import Path

import vqloco  # noqa: F401  (XLA flags, compile cache)
import jax
import numpy as np

from vqloco.training import demo_pairs as demos, gait, gait_config, gait_eval, policy_io
from vqloco.training import metrics_log as logging_lib

CURVE_KEYS = ("train/walltime_s", "train/env_steps", "reward/reward_context", "reward/adversarial",
              "train/episode_return", "train/episode_length", "amp/real_accuracy", "amp/fake_accuracy",
              "vq/perplexity", "train/entropy", "train/kl", "train/env_steps_per_s")


def write_curves(metrics: dict[str, np.ndarray], csv_path: Path, png_path: Path, title: str) -> None:
  """Learning-curve CSV (one row per iteration) and a 2x2 PNG against wall time."""
  keys = ["step"] + [k for k in CURVE_KEYS if k in metrics]
  np.savetxt(csv_path, np.stack([metrics[k] for k in keys], axis=1), delimiter=",", header=",".join(keys),
             comments="", fmt="%.6g")
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  t = metrics["train/walltime_s"] / 60.0
  fig, axes = plt.subplots(2, 2, figsize=(11, 7))
  axes[0, 0].plot(t, metrics["reward/reward_context"], label="r_c (context)")
  axes[0, 0].plot(t, metrics["reward/adversarial"], label="r_g (adversarial, unscaled)")
  axes[0, 0].set(xlabel="wall time (min)", ylabel="mean reward per step")
  axes[0, 0].legend(fontsize=8)
  axes[0, 1].plot(t, metrics["amp/real_accuracy"], label="real (demos) classified real")
  axes[0, 1].plot(t, metrics["amp/fake_accuracy"], label="fake (policy) classified fake")
  axes[0, 1].set(xlabel="wall time (min)", ylabel="discriminator accuracy", ylim=(0, 1))
  axes[0, 1].legend(fontsize=8)
  axes[1, 0].plot(t, metrics["vq/perplexity"], label="code perplexity")
  axes[1, 0].plot(t, np.exp(metrics["train/entropy"]), label="exp(policy entropy)")
  axes[1, 0].set(xlabel="wall time (min)", ylabel="codes")
  axes[1, 0].legend(fontsize=8)
  axes[1, 1].plot(t, metrics["train/episode_length"])
  axes[1, 1].set(xlabel="wall time (min)", ylabel="episode length (control steps)")
  fig.suptitle(title)
  fig.tight_layout()
  fig.savefig(png_path, dpi=110)
  plt.close(fig)


def _fmt(x, digits: int = 3) -> str:
  return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{digits}f}"


def markdown(record: dict) -> str:
  """The result table (paste into benchmarks/RESULTS.md)."""
  ev, tr = record["eval"], record["train"]
  heights, apex = ev["height"], ev.get("height_apex", {})
  lines = [
      f"Stage 2 (gait activation) on `{record['stage1_run']}`, "
      f"{record['minutes'] or record['train']['iterations']} {'min budget' if record['minutes'] else 'iterations'}, "
      f"{record['machine']}.", "",
      "| quantity | value |", "|---|---|",
      f"| demo pairs (s^p, a) | {record['demos']['pairs']} ({record['demos']['seconds']:.0f} s to record) |",
      f"| iterations / env steps | {tr['iterations']} / {tr['env_steps']} |",
      f"| training env steps/s (median) | {_fmt(tr['median_env_steps_per_s'], 0)} |",
      f"| host CPU steal during training, median / max | {_fmt(tr['cpu_steal']['median'])} / "
      f"{_fmt(tr['cpu_steal']['max'])} |",
      f"| context reward r_c per step, first -> last 5 iterations | {_fmt(tr['context_first'])} -> "
      f"{_fmt(tr['context_last'])} |",
      f"| adversarial reward r_g per step, first -> last 5 | {_fmt(tr['adversarial_first'])} -> "
      f"{_fmt(tr['adversarial_last'])} |",
      f"| Fig. 9 mean velocity-tracking reward (96 cells) | {_fmt(ev['mean_velocity_tracking_reward'])} |",
      f"| Fig. 9 mean context reward / fall fraction | {_fmt(ev['mean_context_reward'])} / "
      f"{_fmt(ev['fall_fraction'], 2)} |",
  ]
  lines += [f"| root height at target {h} m: mean / apex | {_fmt(v)} / {_fmt(apex.get(h))} m |"
            for h, v in heights.items()]
  lines.append(f"| heights separated (sit mean < walk mean, jump apex > walk apex) | {ev.get('height_separated')} |")
  lines += [f"| switch time {name} | {_fmt(s, 2)} s |" for name, s in ev["switch_times"].items()]
  return "\n".join(lines) + "\n"


def _first_last(metrics: dict[str, np.ndarray], key: str) -> tuple[float, float]:
  v = metrics.get(key, np.array([np.nan]))
  return float(np.nanmean(v[:5])), float(np.nanmean(v[-5:]))


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("stage1_run", help="a stage-1 run directory (train-imitation)")
  budget = parser.add_mutually_exclusive_group()
  budget.add_argument("--minutes", type=float, default=30.0,
                      help="stage-2 training budget in wall time (the first iteration includes compilation)")
  budget.add_argument("--iterations", type=int, default=None, help="train this many iterations instead")
  parser.add_argument("--demo-seconds", type=float, default=10.0, help="demo rollout per clip, s")
  parser.add_argument("--demo-starts", type=int, default=1,
                      help="demo start times per clip, spread evenly over it (record_demos starts_per_clip)")
  parser.add_argument("--eval-seconds", type=float, default=5.0, help="horizon of each evaluation run, s")
  parser.add_argument("--config", default=None,
                      help="JSON/TOML gait config file or a bundled config name (e.g. stage2_cpu)")
  parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
  parser.add_argument("--out", default="benchmarks/results/learn_gait")
  parser.add_argument("--runs-dir", default="benchmarks/runs/learn_gait")
  args = parser.parse_args()
  out, runs = Path(args.out), Path(args.runs_dir)
  out.mkdir(parents=True, exist_ok=True)
  shutil.rmtree(runs, ignore_errors=True)
  runs.mkdir(parents=True)
  t0 = time.perf_counter()
  demo_info = demos.record_demos(args.stage1_run, runs / "demos.npz", seconds_per_clip=args.demo_seconds,
                                 starts_per_clip=args.demo_starts)
  demo_info["seconds"] = time.perf_counter() - t0
  print(f"demos: {demo_info['pairs']} pairs {demo_info['steps_per_gait']} ({demo_info['seconds']:.0f} s)")
  stage1_env = policy_io.load_run_config(args.stage1_run).env
  config, env_config = gait_config.load_gait_configs(args.config, args.set, stage1_env)
  summary = gait.train_gait_activation(config, args.stage1_run, demos=demo_info["path"], run_dir=runs / "gait",
                                       minutes=None if args.iterations else args.minutes,
                                       iterations=args.iterations, env_config=env_config)
  metrics = logging_lib.read_metrics(runs / "gait")
  write_curves(metrics, out / "curve.csv", out / "curve.png", f"stage 2 on {args.stage1_run}")
  ev_cfg = gait_eval.GaitEvalConfig(seconds=args.eval_seconds, switch_s=args.eval_seconds / 2,
                                    settle_s=min(1.0, args.eval_seconds / 4))
  result = gait_eval.evaluate_gait(runs / "gait", json_path=out / "eval.json", out_dir=out, config=ev_cfg)
  (c0, c1), (a0, a1) = _first_last(metrics, "reward/reward_context"), _first_last(metrics, "reward/adversarial")
  rates = metrics.get("train/env_steps_per_s", np.array([np.nan]))
  rates = rates[np.isfinite(rates)]  # the first iteration of a process (compilation) logs no rate
  record = {
      "stage1_run": str(args.stage1_run), "minutes": None if args.iterations else args.minutes,
      "config_file": args.config, "overrides": args.set,
      "machine": f"{platform.node()} ({jax.devices()[0].platform}, {jax.device_count()} devices)",
      "demos": {k: demo_info[k] for k in ("pairs", "steps_per_gait", "seconds")},
      "train": {"iterations": summary["iterations"], "env_steps": summary["env_steps"],
                "walltime_s": summary["walltime_s"],
                "median_env_steps_per_s": float(np.median(rates)) if len(rates) else None,
                "cpu_steal": logging_lib.steal_summary(metrics),
                "context_first": c0, "context_last": c1, "adversarial_first": a0, "adversarial_last": a1},
      "eval": {k: v for k, v in result.items() if k != "grid"},
  }
  (out / "learn_gait.json").write_text(json.dumps(record, indent=2) + "\n")
  table = markdown(record)
  (out / "learn_gait.md").write_text(table)
  print(table)


if __name__ == "__main__":
  main()
