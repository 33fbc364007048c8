"""Running an exported policy without the training stack: NumPy (and optionally ONNX Runtime), no JAX.

``vqloco export RUN_DIR --out DIR`` writes ``DIR/policy.onnx``, ``policy.npz``, ``policy.json`` (and
``reference.npz`` for a stage-1 policy). This package reads them: :func:`load_exported` gives the policy and
its spec; vqloco.deploy.observe builds its inputs from measurements and turns its outputs into PD targets.
Importing it imports neither JAX nor MuJoCo (tests/deploy checks this in a fresh interpreter).
"""

from vqloco.deploy.bundle import BACKENDS, ExportedPolicy, load_exported, numpy_policy
from vqloco.deploy.forward import NumpyPolicy, load_weights
from vqloco.deploy.layout import ObservationSlice, stage1_layout, stage2_layout
from vqloco.deploy.observe import (
    ObservationHistory,
    compute_context,
    compute_pd_targets,
    future_targets,
    proprio_state,
)
from vqloco.deploy.onnx_policy import OnnxPolicy
from vqloco.deploy.reference import ClipReference, ReferenceTable, load_reference_table
from vqloco.deploy.spec import PolicySpec, read_spec

__all__ = [
    "BACKENDS", "ClipReference", "ExportedPolicy", "NumpyPolicy", "ObservationHistory", "ObservationSlice",
    "OnnxPolicy", "PolicySpec", "ReferenceTable", "compute_context", "compute_pd_targets", "future_targets",
    "load_exported", "load_reference_table", "load_weights", "numpy_policy", "proprio_state", "read_spec",
    "stage1_layout", "stage2_layout",
]
