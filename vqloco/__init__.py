"""vqloco: highly dynamic quadruped behaviours from dog motion capture (Zhang et al.), in MuJoCo MJX.

Importing vqloco sets a safe XLA-CPU default (unless ``XLA_FLAGS`` is set) and enables JAX's persistent
compilation cache; both must happen before JAX initialises its backend, so import vqloco first.
"""

from vqloco import _runtime

_runtime.configure_xla_flags()
_runtime.configure_compilation_cache()

__version__ = "0.1.0"
