"""A process of a 2-process JAX run for tests/test_multiprocess.py: joins the run from the launcher's
environment (vqloco.distributed), then sums its process id over every device forever, printing
``ready <pid> <sum>`` after the first sum; a dead peer leaves it blocked inside a Gloo collective."""

import os
import sys

import vqloco  # noqa: F401  (XLA flags)
from vqloco import distributed

if distributed.initialize_from_env() is None:
  sys.exit("multiprocess_child: run me through vqloco.launch (no VQLOCO_* variables set)")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import NamedSharding, PartitionSpec as P  # noqa: E402

mesh = jax.sharding.Mesh(np.array(jax.devices()), ("d",))
sharding = NamedSharding(mesh, P("d"))
ids = jax.make_array_from_callback((jax.device_count(),), sharding,
                                   lambda index: np.arange(jax.device_count(), dtype=np.float32)[index])
total = jax.jit(jnp.sum, out_shardings=NamedSharding(mesh, P()))
print(f"ready {os.getpid()} {float(total(ids))}", flush=True)
while True:
  float(total(ids))
