"""Learning benchmark of stage 1 (issue 5 item 8): does vqloco learn to imitate, and how fast does it train?

Two phases, each in one process on this machine:

1. ``builtin``: the built-in walk and trot clips (``builtin:walk_*,trot_*``, mirrors included) for
   ``--minutes`` (default 30);
2. ``max``: the real Max walk/run clips ``dog_quad_walkrun_*_ret.txt`` of the shared data for
   ``--max-minutes`` (default 2 x ``--minutes``; skipped when the shared data is absent).

For each phase: the bare env throughput (``jit(scan(vmap(env.step)))`` with Gaussian actions of the initial
policy's std, same batch and unroll as training; 5 runs before and 5 after training, since the machine is
shared), then ``train_imitation`` for the budget, then ``evaluate_imitation`` (randomization on and off).
The throughput ratio compares the median training rate (train/env_steps_per_s, which leaves compilation,
evaluation and checkpoints out) with the median bare rate. Writes to ``--out`` (default
``benchmarks/results/learn_imitation``): ``<phase>_curve.csv`` and ``<phase>_curve.png`` (learning curves
against wall time), ``<phase>_eval.json``, ``learn_imitation_<phases>.json`` and the markdown table
``learn_imitation_<phases>.md`` (paste it into benchmarks/RESULTS.md). Run directories go to ``--runs-dir`` (default
``benchmarks/runs/learn_imitation``, git-ignored: they hold a copy of the clips).

Goals (issue 5): training env steps/s >= 80 % of the bare env; on the built-in trot, normalised imitation
return >= 0.7 with >= 90 % of episodes finishing without a fall, within 30 minutes.

  python benchmarks/learn_imitation.py --minutes 30
  python benchmarks/learn_imitation.py --minutes 3 --max-minutes 3 --set num_envs=128
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import time
from pathlib import Path

import vqloco  # noqa: F401  (XLA flags, compile cache)
import jax
import numpy as np
from jax.sharding import PartitionSpec as P

from vqloco import _runtime, paths
from vqloco.training import evaluate, imitation
from vqloco.training import metrics_log as logging_lib

CURVE_KEYS = (
    "train/walltime_s", "train/env_steps", "train/episode_return", "train/episode_length",
    "episode/normalized_return", "eval/normalized_return", "eval/success_rate", "vq/perplexity",
    "train/env_steps_per_s", "train/learning_rate", "train/kl", "train/action_std",
)
BUILTIN_CLIPS = "builtin:walk_*,trot_*"
BARE_REPEATS = 5
MAX_PATTERN = "dog_quad_walkrun_*_ret.txt"


def make_bare_env_run(env, num_envs: int, unroll: int, action_std: float, num_devices: int = 0):
  """A timer of ``scan(vmap(env.step))`` over ``unroll`` steps with N(0, std²) actions (compiled here),
  its batch split over the first ``num_devices`` devices (0: all) exactly as training splits it.

  Returns ``rates(repeats) -> [repeats]`` control steps/s of consecutive runs.
  """
  devices = jax.devices()[: num_devices or jax.device_count()]
  mesh = jax.sharding.Mesh(np.array(devices), ("devices",))
  split = jax.sharding.NamedSharding(mesh, P("devices"))
  state = jax.jit(jax.vmap(env.reset), out_shardings=split)(jax.random.split(jax.random.PRNGKey(1), num_envs))
  local = num_envs // len(devices)

  def run(s, key):
    key = jax.random.fold_in(key, jax.lax.axis_index("devices"))

    def body(s, k):
      a = action_std * jax.random.normal(k, (local, env.action_size))
      return jax.vmap(env.step)(s, a), None

    return jax.lax.scan(body, s, jax.random.split(key, unroll))[0]

  sharded = jax.shard_map(run, mesh=mesh, in_specs=(P("devices"), P()), out_specs=P("devices"),
                          check_vma=False)
  compiled = jax.jit(sharded, out_shardings=split).lower(state, jax.random.PRNGKey(0)).compile()
  holder = {"state": jax.block_until_ready(compiled(state, jax.random.PRNGKey(0))), "i": 0}

  def rates(repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
      holder["i"] += 1
      t0 = time.perf_counter()
      holder["state"] = jax.block_until_ready(compiled(holder["state"], jax.random.PRNGKey(holder["i"])))
      out.append(num_envs * unroll / (time.perf_counter() - t0))
    return out

  return rates


def write_curves(metrics: dict[str, np.ndarray], csv_path: Path, png_path: Path, bare: float, title: str):
  """Learning-curve CSV (one row per iteration) and a 2x2 PNG against wall time."""
  keys = ["step"] + [k for k in CURVE_KEYS if k in metrics]
  rows = np.stack([metrics[k] for k in keys], axis=1)
  np.savetxt(csv_path, rows, delimiter=",", header=",".join(keys), comments="", fmt="%.6g")
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  t = metrics["train/walltime_s"] / 60.0
  fig, axes = plt.subplots(2, 2, figsize=(11, 7))
  ax = axes[0, 0]
  ax.plot(t, metrics["episode/normalized_return"], label="train episodes (randomized, random start)")
  if "eval/normalized_return" in metrics:
    ok = np.isfinite(metrics["eval/normalized_return"])
    ax.plot(t[ok], metrics["eval/normalized_return"][ok], "o-", label="eval (nominal, full clips)")
    ax.plot(t[ok], metrics["eval/success_rate"][ok], "s--", label="eval success rate")
  ax.set(xlabel="wall time (min)", ylabel="normalized imitation return", ylim=(0, 1))
  ax.legend(fontsize=8)
  axes[0, 1].plot(t, metrics["train/episode_return"])
  axes[0, 1].set(xlabel="wall time (min)", ylabel="episode return (sum of rewards)")
  axes[1, 0].plot(t, metrics["vq/perplexity"])
  axes[1, 0].set(xlabel="wall time (min)", ylabel="codebook perplexity")
  axes[1, 1].plot(t, metrics["train/env_steps_per_s"], label="training")
  axes[1, 1].axhline(bare, color="k", ls="--", label="bare env")
  axes[1, 1].axhline(0.8 * bare, color="r", ls=":", label="80 % of bare")
  axes[1, 1].set(xlabel="wall time (min)", ylabel="env steps/s")
  axes[1, 1].legend(fontsize=8)
  fig.suptitle(title)
  fig.tight_layout()
  fig.savefig(png_path, dpi=110)
  plt.close(fig)


def run_phase(name: str, clips, minutes: float, overrides: list[str], out: Path, runs: Path,
              eval_every: int, config_file: str | None = None) -> dict:
  """Bare env rate, training, evaluation and outputs of one phase; returns its result record."""
  config, env_config = imitation.load_configs(config_file, overrides)
  clip_list, _ = imitation.resolve_clips(clips)
  env = imitation.make_env(clip_list, env_config)
  ppo = config.ppo
  print(f"[{name}] {len(clip_list)} clips, {ppo.num_envs} envs x {ppo.unroll_length} steps", flush=True)
  bare_rates = make_bare_env_run(env, ppo.num_envs, ppo.unroll_length, config.network.init_std,
                                ppo.num_devices)
  before = bare_rates(BARE_REPEATS)
  print(f"[{name}] bare env: median {np.median(before):.0f}, best {max(before):.0f} env steps/s", flush=True)
  run_dir = runs / name
  shutil.rmtree(run_dir, ignore_errors=True)
  summary = imitation.train_imitation(config, clips=clips, run_dir=run_dir, minutes=minutes,
                                      env_config=env_config, eval_every=eval_every)
  after = bare_rates(BARE_REPEATS)  # the machine is shared: measure the bare env again after training
  bare, bare_best = float(np.median(before + after)), float(max(before + after))
  metrics = logging_lib.read_metrics(run_dir)
  for key in CURVE_KEYS:  # a very short run may lack some (e.g. no rate after a single iteration)
    metrics.setdefault(key, np.full(len(metrics["step"]), np.nan))
  rates = metrics["train/env_steps_per_s"][np.isfinite(metrics["train/env_steps_per_s"])]
  train_rate = float(np.median(rates)) if rates.size else math.nan
  train_best = float(np.max(rates)) if rates.size else math.nan
  # Wall-clock rate after the first (compiling) iteration: host-loop time (logging), slow iterations and
  # evaluations all count, so it is a lower bound of the training rate (exact with --eval-every 0).
  steps, wall = metrics["train/env_steps"], metrics["train/walltime_s"]
  train_wall = float((steps[-1] - steps[0]) / (wall[-1] - wall[0])) if len(steps) > 1 else math.nan
  write_curves(metrics, out / f"{name}_curve.csv", out / f"{name}_curve.png", bare,
               f"{name}: {len(clip_list)} clips, {summary['iterations']} iterations")
  result = evaluate.evaluate_imitation(run_dir, json_path=out / f"{name}_eval.json")
  ret = metrics["episode/normalized_return"]
  k = max(1, len(ret) // 10)
  record = {
      "phase": name, "clips": [c.name for c in clip_list], "minutes": minutes, "overrides": overrides,
      "iterations": summary["iterations"], "env_steps": summary["env_steps"],
      "bare_env_steps_per_s": bare, "train_env_steps_per_s": train_rate, "ratio": train_rate / bare,
      "bare_env_steps_per_s_best": bare_best, "train_env_steps_per_s_best": train_best,
      "ratio_best": train_best / bare_best, "train_env_steps_per_s_wall": train_wall,
      "ratio_wall": train_wall / bare, "devices": config.ppo.num_devices or jax.device_count(),
      "bare_rates_before": before, "bare_rates_after": after, "cpu_steal": logging_lib.steal_summary(metrics),
      "train_normalized_return_first": float(np.nanmean(ret[:k])),
      "train_normalized_return_last": float(np.nanmean(ret[-k:])),
      "eval": {n: result[n] for n in result["meta"]["clips"]},
      "mean_normalized_return": result["mean_normalized_return"],
      "mean_success_rate": result["mean_success_rate"], "summary": result["summary"],
  }
  print(f"[{name}] {summary['iterations']} iterations; train {train_rate:.0f} env steps/s = "
        f"{100 * record['ratio']:.0f} % of bare; normalized return (train episodes) "
        f"{record['train_normalized_return_first']:.3f} -> {record['train_normalized_return_last']:.3f}; "
        f"eval {result['mean_normalized_return']:.3f}, success {result['mean_success_rate']:.2f}", flush=True)
  return record


def _steal(record: dict, which: str) -> str:
  value = record.get("cpu_steal", {}).get(which)
  return "n/a" if value is None else f"{100 * value:.0f} %"


def markdown(records: list[dict], meta: dict) -> str:
  """The evaluation table and throughput of every phase as a markdown snippet."""
  lines = ["## Stage-1 learning benchmark (`benchmarks/learn_imitation.py`)", "",
           f"Machine: {meta['cpu_count']} CPU cores, {meta['platform']}, jax {meta['jax']}; "
           f"config file: `{meta.get('config_file') or 'none (defaults)'}`; overrides: "
           f"`{' '.join(meta['overrides']) or 'none'}`.", ""]
  for r in records:
    lines += [f"### {r['phase']}: {r['minutes']:g} min, {r['iterations']} iterations, "
              f"{r['env_steps'] / 1e6:.2f} M env steps", "",
              f"Throughput (medians): training {r['train_env_steps_per_s']:.0f} env steps/s vs bare env "
              f"{r['bare_env_steps_per_s']:.0f} = **{100 * r['ratio']:.0f} %** (goal >= 80 %; best vs best "
              f"{100 * r['ratio_best']:.0f} %; wall clock incl. logging and evaluations "
              f"{r['train_env_steps_per_s_wall']:.0f} = {100 * r['ratio_wall']:.0f} %; {r['devices']} device(s); "
              f"host CPU steal median / max {_steal(r, 'median')} / {_steal(r, 'max')}). "
              f"Normalized return of training episodes {r['train_normalized_return_first']:.3f} -> "
              f"{r['train_normalized_return_last']:.3f}.", "",
              "| clip | gait | return (nominal) | success | joint RMSE rad | root err m | stance slip m/s "
              "| return (rand.) | success (rand.) | codes used |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name, e in r["eval"].items():
      on = e.get("randomization_on", {})
      codes = sum(g["codes_used"] for g in e["codebook"].values())
      lines.append(f"| {name} | {e['gait']} | {e['normalized_return']:.3f} | {e['success_rate']:.2f} | "
                   f"{e['joint_rmse_rad']:.3f} | {e['root_pos_error_m']:.3f} | "
                   f"{e.get('stance_slip_m_s', math.nan):.3f} | {on.get('normalized_return', math.nan):.3f} | "
                   f"{on.get('success_rate', math.nan):.2f} | "
                   f"{codes} |")
    lines += ["", f"Mean normalized return {r['mean_normalized_return']:.3f}, mean success rate "
              f"{r['mean_success_rate']:.2f} (nominal). Curves: `{r['phase']}_curve.png`.", ""]
  return "\n".join(lines)


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--minutes", type=float, default=30.0, help="built-in phase budget")
  parser.add_argument("--max-minutes", type=float, default=None,
                      help="Max phase budget (default 2x --minutes)")
  parser.add_argument("--phases", nargs="+", choices=("builtin", "max"), default=["builtin", "max"])
  parser.add_argument("--eval-every", type=int, default=20, help="iterations between evaluations")
  parser.add_argument("--config", default=None, help="JSON/TOML config file or a bundled config name (e.g. stage1_cpu)")
  parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override")
  parser.add_argument("--out", default="benchmarks/results/learn_imitation")
  parser.add_argument("--runs-dir", default="benchmarks/runs/learn_imitation")
  parser.add_argument("--cpu-devices", type=int, default=None,
                      help="forced XLA-CPU devices to split the envs over (vqloco --cpu-devices)")
  args = parser.parse_args()
  if args.cpu_devices is not None:
    _runtime.set_cpu_devices(args.cpu_devices)
  out, runs = Path(args.out), Path(args.runs_dir)
  out.mkdir(parents=True, exist_ok=True)
  meta = dict(cpu_count=os.cpu_count(), platform=platform.platform(), jax=jax.__version__,
              devices=[str(d) for d in jax.devices()], overrides=args.set, config_file=args.config)
  records = []
  if "builtin" in args.phases:
    records.append(run_phase("builtin", BUILTIN_CLIPS, args.minutes, args.set, out, runs, args.eval_every,
                             args.config))
  if "max" in args.phases:
    folder = paths.shared_data_dir()
    if folder is None:
      print(f"[max] skipped: shared data not found (${paths.DATA_ENV_VAR} or ../shared/data)")
    else:
      files = sorted((folder / "lifelike_max_motions").glob(MAX_PATTERN))
      minutes = args.max_minutes if args.max_minutes is not None else 2 * args.minutes
      records.append(run_phase("max", files, minutes, args.set, out, runs, args.eval_every, args.config))
  # One record per set of phases, so a builtin and a max run can go side by side in the same --out.
  stem = "learn_imitation" + "".join(f"_{r['phase']}" for r in records)
  (out / f"{stem}.json").write_text(json.dumps(dict(meta=meta, phases=records), indent=2) + "\n")
  (out / f"{stem}.md").write_text(markdown(records, meta))
  print(f"wrote {out}/{stem}.md")


if __name__ == "__main__":
  main()
