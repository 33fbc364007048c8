"""Stage-1 training throughput against the bare env, for several PPO settings, in one process.

The host's speed drifts by up to 1.7x within a day (benchmarks/RESULTS.md, "Stage-2 learning", E14), so separate runs do
not compare. This script builds, in one process on the same env, the jitted training iteration of every
``--variant`` (a comma-separated list of ``key=value`` overrides of ``--config``; ``""`` is the config as is)
and the bare env (``jit(scan(vmap(env.step)))``, Gaussian actions, same batch, unroll and device split as
training: ``learn_imitation.make_bare_env_run``). It then times them in interleaved rounds (each round: bare,
then every variant, ``--calls`` calls each), so drift hits all of them alike, and reports env steps/s
(median and best over all calls) and the ratio training / bare (median / median). Native MuJoCo
(``mujoco.rollout`` of the same model, same batch and physics steps, ``env_step.native_rate``) is timed in the
same process, once after the rounds, as the reference the project's ratios are taken against.

  python benchmarks/train_throughput.py --cpu-devices 2 --variant "" --variant ppo.update_epochs=2 \\
      --variant ppo.update_epochs=1 --json benchmarks/results/train_throughput.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import vqloco  # noqa: F401  (XLA flags, compile cache)
import jax
import numpy as np

from vqloco import _runtime
from vqloco.training import imitation, imitation_ppo, policy_io

sys.path.insert(0, str(Path(__file__).parent))
import env_step  # noqa: E402
import learn_imitation  # noqa: E402

BUILTIN_CLIPS = "builtin:walk_*,trot_*"


def _overrides(variant: str) -> list[str]:
  return [item.strip() for item in variant.split(",") if item.strip()]


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--config", default="stage1_cpu", help="JSON/TOML config file or a bundled config name")
  parser.add_argument("--variant", action="append", default=None, metavar="K=V[,K=V...]",
                      help="overrides of one variant (repeatable; \"\" = the config as is)")
  parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                      help="override a key of --config for every variant (num_envs=4096, num_minibatches=128)")
  parser.add_argument("--clips", default=BUILTIN_CLIPS)
  parser.add_argument("--rounds", type=int, default=6)
  parser.add_argument("--calls", type=int, default=3, help="timed calls per variant and round")
  parser.add_argument("--cpu-devices", type=int, default=None, help="forced XLA-CPU devices (vqloco --cpu-devices)")
  parser.add_argument("--json", default=None, help="write the results here")
  args = parser.parse_args()
  if args.cpu_devices is not None:
    _runtime.set_cpu_devices(args.cpu_devices)
  variants = args.variant if args.variant is not None else [""]
  base, env_config = imitation.load_configs(args.config, args.set)
  env = imitation.make_env(imitation.resolve_clips(args.clips)[0], env_config)
  steps_per_iteration = base.ppo.num_envs * base.ppo.unroll_length
  runners = {}
  for variant in variants:
    train = base.with_overrides(_overrides(variant))
    if (train.ppo.num_envs, train.ppo.unroll_length) != (base.ppo.num_envs, base.ppo.unroll_length):
      parser.error(f"--variant {variant!r}: num_envs and unroll_length must stay those of --config")
    nets = policy_io.make_networks(train, env_config)
    trainer = imitation_ppo.make_train(train, env, nets)
    runners[variant or "(config)"] = {"step": trainer.step, "state": trainer.init(jax.random.PRNGKey(0))}
  action_std = float(base.network.init_std)
  bare = learn_imitation.make_bare_env_run(env, base.ppo.num_envs, base.ppo.unroll_length, action_std)

  def time_calls(runner: dict, calls: int) -> list[float]:
    rates = []
    for _ in range(calls):
      t0 = time.perf_counter()
      runner["state"], metrics = runner["step"](runner["state"])
      jax.block_until_ready(metrics)
      rates.append(steps_per_iteration / (time.perf_counter() - t0))
    return rates

  for runner in runners.values():  # compile and warm up
    time_calls(runner, 2)
  rates = {name: [] for name in runners} | {"bare env": []}
  for round_index in range(args.rounds):
    rates["bare env"] += bare(args.calls)
    for name, runner in runners.items():
      rates[name] += time_calls(runner, args.calls)
    print(f"round {round_index + 1}/{args.rounds} done", flush=True)
  substeps = env.physics.n_substeps
  native_physics = env_step.native_rate(env.physics.robot.model, base.ppo.num_envs,
                                        base.ppo.unroll_length * substeps, repeats=args.calls)
  native = native_physics / substeps  # in control (env) steps/s
  bare_median = float(np.median(rates["bare env"]))
  rows = [
      dict(variant=name, median_env_steps_per_s=float(np.median(v)), best_env_steps_per_s=float(np.max(v)),
           median_over_bare=float(np.median(v)) / bare_median,
           median_over_native=float(np.median(v)) / native,
           seconds_per_iteration=steps_per_iteration / float(np.median(v)))
      for name, v in rates.items()
  ]
  print(f"{'variant':<40} {'median sps':>10} {'best sps':>9} {'s / it':>7} {'/ bare':>7} {'/ native':>8}")
  for row in rows:
    print(f"{row['variant']:<40} {row['median_env_steps_per_s']:>10.0f} {row['best_env_steps_per_s']:>9.0f} "
          f"{row['seconds_per_iteration']:>7.3f} {row['median_over_bare']:>7.2f} {row['median_over_native']:>8.3f}")
  print(f"native MuJoCo (mujoco.rollout, {os.cpu_count()} threads): {native:.0f} control steps/s "
        f"({native_physics:.0f} physics steps/s)")
  if args.json:
    meta = dict(config=args.config, overrides=args.set, clips=args.clips, num_envs=base.ppo.num_envs,
                unroll_length=base.ppo.unroll_length, rounds=args.rounds, calls=args.calls,
                devices=[str(d) for d in jax.devices()], cpu_count=os.cpu_count(), platform=platform.platform(),
                jax=jax.__version__, xla_flags=os.environ.get("XLA_FLAGS"), substeps=substeps,
                native_env_steps_per_s=native, native_physics_steps_per_s=native_physics)
    Path(args.json).write_text(json.dumps(dict(meta=meta, results=rows), indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
  main()
