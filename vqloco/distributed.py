"""Several processes training one run on JAX's multi-controller runtime: start-up from environment variables
and the few cross-process agreements the host loop needs.

One process per host (or per local group of devices) runs the same ``vqloco`` command. Before the first JAX
computation each reads :data:`COORDINATOR_VAR`, :data:`NUM_PROCESSES_VAR` and :data:`PROCESS_ID_VAR`
(:func:`settings_from_env`; ``vqloco launch`` sets them for local processes, a cluster script sets them from
e.g. ``SLURM_PROCID`` / ``SLURM_NTASKS``) and calls ``jax.distributed.initialize`` with CPU collectives
through Gloo (:func:`initialize_from_env`). From then on ``jax.devices()`` lists every process's devices, the
training mesh (vqloco.learning.sharded_ppo) spans them, and each process computes only its own devices' env
shards; parameters are replicated, so the values a host reads back (metrics, the iteration) are the same in
every process.

What differs by process: only process 0 (:func:`is_primary`) writes the run folder's own files (config, clips,
metrics, TensorBoard, summary) and runs evaluations; orbax checkpoints are written by every process (each its
own shards). Host decisions that depend on time or signals (a ``--minutes`` budget, SIGINT) are agreed on
with :func:`all_agree` so that every process runs the same number of iterations.

Imports no JAX at module level: ``vqloco launch`` and the settings check stay light.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Mapping

COORDINATOR_VAR = "VQLOCO_COORDINATOR"  # host:port of process 0's coordination service
NUM_PROCESSES_VAR = "VQLOCO_NUM_PROCESSES"
PROCESS_ID_VAR = "VQLOCO_PROCESS_ID"
VARS = (COORDINATOR_VAR, NUM_PROCESSES_VAR, PROCESS_ID_VAR)
CPU_COLLECTIVES = "gloo"  # XLA:CPU's cross-process collectives (NCCL serves GPUs without a setting)


@dataclasses.dataclass(frozen=True)
class DistributedSettings:
  """How this process joins a multi-process run.

  Attributes:
    coordinator: ``host:port`` of process 0's coordination service (every process gives the same).
    num_processes: processes in the run (>= 1).
    process_id: this process's index in ``[0, num_processes)``.
  """

  coordinator: str
  num_processes: int
  process_id: int

  def __post_init__(self):
    host, _, port = self.coordinator.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
      raise ValueError(f"{COORDINATOR_VAR}: expected host:port (e.g. 127.0.0.1:61234), got {self.coordinator!r}")
    if isinstance(self.num_processes, bool) or self.num_processes < 1:
      raise ValueError(f"{NUM_PROCESSES_VAR}: expected an integer >= 1, got {self.num_processes!r}")
    if isinstance(self.process_id, bool) or not 0 <= self.process_id < self.num_processes:
      raise ValueError(f"{PROCESS_ID_VAR}: expected an integer in [0, {self.num_processes}), got {self.process_id!r}")


def _int_var(environ: Mapping[str, str], name: str) -> int:
  text = environ[name].strip()
  try:
    return int(text)
  except ValueError:
    raise ValueError(f"{name}: expected an integer, got {environ[name]!r}") from None


def settings_from_env(environ: Mapping[str, str] | None = None) -> DistributedSettings | None:
  """The settings in ``environ`` (default ``os.environ``), or None when none of :data:`VARS` is set.

  Raises:
    ValueError: some but not all of the variables are set, or a value is malformed (naming the variable).
  """
  environ = os.environ if environ is None else environ
  present = [name for name in VARS if environ.get(name, "").strip()]
  if not present:
    return None
  missing = [name for name in VARS if name not in present]
  if missing:
    raise ValueError(f"multi-process settings: {', '.join(present)} set but {', '.join(missing)} missing "
                     f"(set all of {', '.join(VARS)}, or none)")
  return DistributedSettings(environ[COORDINATOR_VAR].strip(), _int_var(environ, NUM_PROCESSES_VAR),
                             _int_var(environ, PROCESS_ID_VAR))


_JOINED: list[DistributedSettings] = []  # the settings this process joined a run with (at most one)


def joined() -> bool:
  """Whether this process joined a run of several processes through :func:`initialize`."""
  return bool(_JOINED)


def leave() -> None:
  """Waits for every process at a barrier, then leaves the run (``jax.distributed.shutdown``) from the caller's
  thread, before any of the interpreter's exit steps."""
  import jax  # noqa: PLC0415

  barrier("vqloco_command_done")
  jax.distributed.shutdown()


def exit_now(code: int) -> None:
  """Ends the process at once with ``code`` after flushing stdout and stderr: a process that failed in a run
  of several must not wait in JAX's exit for the others (they wait for it inside a collective)."""
  import sys  # noqa: PLC0415

  for stream in (sys.stdout, sys.stderr):
    try:
      stream.flush()
    except (OSError, ValueError):
      pass
  os._exit(code)


def initialize(settings: DistributedSettings) -> None:
  """Joins the run of ``settings`` (``jax.distributed.initialize``, Gloo CPU collectives); must come before
  the first JAX computation of the process. Blocks until every process has joined (JAX's own time-out)."""
  import jax  # noqa: PLC0415

  jax.config.update("jax_cpu_collectives_implementation", CPU_COLLECTIVES)
  jax.distributed.initialize(coordinator_address=settings.coordinator, num_processes=settings.num_processes,
                             process_id=settings.process_id)
  _JOINED.append(settings)


def initialize_from_env(environ: Mapping[str, str] | None = None) -> DistributedSettings | None:
  """:func:`initialize` with :func:`settings_from_env`'s settings; nothing (None) when they are not set."""
  settings = settings_from_env(environ)
  if settings is not None and settings.num_processes > 1:
    initialize(settings)
  return settings


# ------------------------------------------------------------------------------ cross-process agreement


def process_count() -> int:
  """Processes in this run (1 without ``jax.distributed``)."""
  import jax  # noqa: PLC0415

  return jax.process_count()


def is_primary() -> bool:
  """Whether this process writes the run folder's own files (process 0)."""
  import jax  # noqa: PLC0415

  return jax.process_index() == 0


def barrier(name: str) -> None:
  """Waits until every process reached the barrier ``name`` (nothing with one process)."""
  if process_count() > 1:
    from jax.experimental import multihost_utils  # noqa: PLC0415

    multihost_utils.sync_global_devices(name)


def all_agree(flag: bool) -> bool:
  """True when ``flag`` is true in every process (the logical AND over processes; ``flag`` itself with one)."""
  if process_count() == 1:
    return bool(flag)
  import numpy as np  # noqa: PLC0415
  from jax.experimental import multihost_utils  # noqa: PLC0415

  return bool(np.all(multihost_utils.process_allgather(np.asarray(bool(flag)))))


def from_primary(value: int) -> int:
  """Process 0's ``value`` (an int), in every process."""
  if process_count() == 1:
    return int(value)
  import numpy as np  # noqa: PLC0415
  from jax.experimental import multihost_utils  # noqa: PLC0415

  return int(multihost_utils.broadcast_one_to_all(np.asarray(value, np.int64)))


def host_value(leaf: Any) -> Any:
  """A numpy copy of a whole array in this process: a local or replicated array is read directly, an array
  split over processes is gathered from all of them (a collective: every process must call it, in the
  same order); anything else is returned as it is."""
  import jax  # noqa: PLC0415

  if not isinstance(leaf, jax.Array):
    return leaf
  if leaf.is_fully_addressable or leaf.is_fully_replicated:
    return jax.device_get(leaf)
  from jax.experimental import multihost_utils  # noqa: PLC0415

  return multihost_utils.process_allgather(leaf, tiled=True)


def to_global(value: Any, sharding: Any) -> Any:
  """``value`` (an array with the same contents in every process) laid out as a global array of ``sharding``,
  each process filling only its own devices' shards."""
  import jax  # noqa: PLC0415
  import numpy as np  # noqa: PLC0415

  if jax.dtypes.issubdtype(getattr(value, "dtype", np.float32), jax.dtypes.prng_key):
    data = to_global(jax.random.key_data(value), sharding)
    return jax.random.wrap_key_data(data, impl=jax.random.key_impl(value))
  host = np.asarray(host_value(value))
  return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def replicate(tree: Any, mesh: Any) -> Any:
  """``tree`` (the same arrays in every process) replicated over every device of ``mesh``: committed to the
  default device with one process (as ``jax.device_put``), a replicated global array with several."""
  import jax  # noqa: PLC0415

  if process_count() == 1:
    return jax.device_put(tree)
  sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
  return jax.tree.map(lambda x: to_global(x, sharding), tree)
