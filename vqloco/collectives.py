"""Cross-device sums and means of whole pytrees as ONE collective each (one all-reduce per call, not per leaf).

XLA:CPU issues one all-reduce per leaf of a ``jax.lax.psum`` / ``pmean`` over a pytree, and across processes
(Gloo) each is a round trip every process waits for: the 20-leaf parameter tree took 3.2 ms per mean against
1.5 ms for the same bytes as one array, and fusing the per-minibatch means lifted 2 processes x 1 device from
0.59 to 0.86-0.90 of 1 process x 2 devices with pinned processes (benchmarks/RESULTS.md E26b). The leaves are raveled into one vector
of their common dtype, reduced, and unraveled; ``pmean`` is ``psum / axis size`` either way, so the results
are bitwise those of the per-leaf collectives.
"""

from __future__ import annotations

from typing import Any

import jax
from jax.flatten_util import ravel_pytree


def psum(tree: Any, axis_name: str) -> Any:
  """``jax.lax.psum(tree, axis_name)`` as one all-reduce (every leaf of one floating dtype)."""
  flat, unravel = ravel_pytree(tree)
  return unravel(jax.lax.psum(flat, axis_name))


def pmean(tree: Any, axis_name: str) -> Any:
  """``jax.lax.pmean(tree, axis_name)`` as one all-reduce (every leaf of one floating dtype)."""
  flat, unravel = ravel_pytree(tree)
  return unravel(jax.lax.pmean(flat, axis_name))
