"""Seconds per gradient all-reduce of the stage-1 parameters over 2 devices: 2 forced devices of one process
(in-process XLA:CPU collective) against 2 processes x 1 device (Gloo over TCP on 127.0.0.1).

The PPO core averages the gradient of every parameter once per minibatch (vqloco.learning.sharded_ppo
.gradient_step: ``pmean(grads)``), so one iteration all-reduces parameter bytes x minibatches x epochs.
This times exactly that collective on a pytree of the stage-1 networks' parameters (the config's sizes),
inside ``shard_map`` as in training, plus the same bytes as one flat array, the host loop's per-iteration stop agreement
(vqloco.distributed.all_agree) and an all-reduce of one float (the latency part of a call).

  python benchmarks/allreduce.py --cpu-devices 2 --json one_process.json
  2 processes: under vqloco.launch.launch (benchmarks/scaling.py runs both ways)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import vqloco  # noqa: F401  (XLA flags, compile cache)
from vqloco import _runtime, distributed


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--config", default="stage1_cpu")
  parser.add_argument("--calls", type=int, default=200, help="timed all-reduces (after 10 warm-up calls)")
  parser.add_argument("--cpu-devices", type=int, default=None)
  parser.add_argument("--json", default=None)
  args = parser.parse_args()
  if args.cpu_devices is not None:
    _runtime.set_cpu_devices(args.cpu_devices)
  distributed.initialize_from_env()

  import jax  # noqa: PLC0415
  import jax.numpy as jnp  # noqa: PLC0415
  import numpy as np  # noqa: PLC0415
  from jax.sharding import NamedSharding, PartitionSpec as P  # noqa: PLC0415

  from vqloco.learning import sharded_ppo  # noqa: PLC0415
  from vqloco.training import imitation, policy_io  # noqa: PLC0415

  config, env_config = imitation.load_configs(args.config, [])
  nets = policy_io.make_networks(config, env_config)
  params = jax.eval_shape(nets.init, jax.random.PRNGKey(0))
  leaves = jax.tree.leaves(params)
  param_bytes = sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in leaves)
  mesh = jax.sharding.Mesh(np.array(jax.devices()), (sharded_ppo.AXIS,))
  replicated = NamedSharding(mesh, P())
  grads = jax.tree.map(lambda x: distributed.to_global(np.ones(x.shape, x.dtype), replicated), params)

  def body(g):
    return jax.lax.pmean(g, sharded_ppo.AXIS)

  reduce = jax.jit(jax.shard_map(body, mesh=mesh, in_specs=P(), out_specs=P(), check_vma=False))

  def timed(fn, calls):
    out = []
    for _ in range(calls):
      t0 = time.perf_counter()
      jax.block_until_ready(fn())
      out.append(time.perf_counter() - t0)
    return out

  timed(lambda: reduce(grads), 10)
  reduce_s = timed(lambda: reduce(grads), args.calls)
  flat = distributed.to_global(np.ones((param_bytes // 4,), np.float32), replicated)  # the same bytes, one array
  timed(lambda: reduce(flat), 10)
  flat_s = timed(lambda: reduce(flat), args.calls)
  tiny = distributed.to_global(np.ones((1,), np.float32), replicated)  # one float: the latency of a call
  timed(lambda: reduce(tiny), 10)
  tiny_s = timed(lambda: reduce(tiny), args.calls)
  agree_s = timed(lambda: distributed.all_agree(True), min(args.calls, 50))
  ppo = config.ppo
  per_iteration = ppo.num_minibatches * ppo.update_epochs
  result = dict(
      processes=jax.process_count(), devices=jax.device_count(), config=args.config,
      param_leaves=len(leaves), param_bytes=param_bytes, allreduces_per_iteration=per_iteration,
      bytes_per_iteration=param_bytes * per_iteration,
      allreduce_s_median=float(np.median(reduce_s)), allreduce_s_p90=float(np.percentile(reduce_s, 90)),
      allreduce_s_per_iteration=float(np.median(reduce_s)) * per_iteration,
      one_array_allreduce_s_median=float(np.median(flat_s)),
      one_float_allreduce_s_median=float(np.median(tiny_s)),
      stop_agreement_s_median=float(np.median(agree_s)),
  )
  if distributed.is_primary():
    print(json.dumps(result, indent=2), flush=True)
    if args.json:
      Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
  main()
