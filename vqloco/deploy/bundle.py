"""An export directory (``vqloco export``) loaded for running: its spec, its policy and its references."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import numpy as np

from vqloco.deploy import forward, spec as spec_lib
from vqloco.deploy.onnx_policy import OnnxPolicy
from vqloco.deploy.reference import ReferenceTable, load_reference_table

BACKENDS = ("numpy", "onnx")
PolicyFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclasses.dataclass(frozen=True, eq=False)
class ExportedPolicy:
  """A runnable export: ``policy(obs) -> (action, code)`` with the spec that says how to use it.

  Attributes:
    directory: the export directory.
    spec: its ``policy.json``.
    policy: the forward pass (:class:`~vqloco.deploy.forward.NumpyPolicy` or
      :class:`~vqloco.deploy.onnx_policy.OnnxPolicy`).
    backend: ``numpy`` or ``onnx``.
    reference: the stage-1 reference clips (None for stage 2).
  """

  directory: Path
  spec: spec_lib.PolicySpec
  policy: PolicyFn
  backend: str
  reference: ReferenceTable | None


def numpy_policy(directory: str | Path, spec: spec_lib.PolicySpec) -> forward.NumpyPolicy:
  """The NumPy forward of an export directory's ``policy.npz``."""
  network = spec.sections["network"]
  weights = forward.load_weights(Path(directory) / spec.sections["weights"])
  policy = forward.NumpyPolicy(weights, network["selection"], network["activation"])
  if policy.input_size != spec.observation_size:
    raise ValueError(f"{directory}: policy.npz takes {policy.input_size} inputs, policy.json describes "
                     f"{spec.observation_size}")
  return policy


def load_exported(directory: str | Path, backend: str = "numpy", threads: int = 1) -> ExportedPolicy:
  """Loads an export directory for running with ``backend`` (``numpy`` or ``onnx``; ONNX Runtime uses
  ``threads`` intra-op threads).

  Raises:
    FileNotFoundError: missing directory or file (named).
    ValueError: an unknown backend, or files that do not fit together.
  """
  if backend not in BACKENDS:
    raise ValueError(f"policy backend must be one of {BACKENDS}, got {backend!r}")
  directory = Path(directory)
  spec = spec_lib.read_spec(directory)
  if backend == "numpy":
    policy: PolicyFn = numpy_policy(directory, spec)
  else:
    policy = OnnxPolicy(directory / spec.sections["onnx"]["file"], threads=threads)
    if policy.input_size != spec.observation_size:
      raise ValueError(f"{directory}: policy.onnx takes {policy.input_size} inputs, policy.json describes "
                       f"{spec.observation_size}")
  reference = None
  if spec.stage == 1:
    reference = load_reference_table(directory / spec.sections["stage1"]["reference_file"])
  return ExportedPolicy(directory=directory, spec=spec, policy=policy, backend=backend, reference=reference)
