"""vqloco: highly dynamic quadruped behaviours from dog motion capture (Zhang et al.), in MuJoCo MJX.

Importing vqloco sets a safe XLA-CPU default (unless ``XLA_FLAGS`` is set) and enables JAX's persistent
compilation cache; both must happen before JAX initialises its backend, so import vqloco first.
Without a display (and without ``MUJOCO_GL``) it picks headless EGL/OSMesa rendering for MuJoCo.
The first import of ``mujoco.mjx`` (by vqloco or brax) prints without its harmless "Failed to import warp"
message. Importing vqloco itself imports neither JAX nor MuJoCo, so the exported-policy runtime
(vqloco.deploy) runs where JAX is not installed.
"""

from vqloco import _runtime

try:
  _runtime.configure_xla_flags()
  _runtime.configure_compilation_cache()
  _runtime.configure_mujoco_gl()  # before mujoco is first imported: headless rendering without a display
  # brax imports mujoco.mjx, which prints "Failed to import warp" on machines without warp; silence that import.
  _runtime.quiet_mjx_on_import()
except KeyboardInterrupt:
  if not _runtime.started_as_cli():
    raise
  import sys

  print(_runtime.INTERRUPTED_WHILE_STARTING, file=sys.stderr)
  sys.exit(130)

__version__ = "0.1.0"


def load_policy(run_dir):
  """Rebuilds a trained stage-1 policy ``policy(obs) -> action`` from a run directory (lazy import).

  See vqloco.training.policy_io.load_policy.
  """
  from vqloco.training.policy_io import load_policy as f  # noqa: PLC0415

  return f(run_dir)
