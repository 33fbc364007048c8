"""Exporting trained policies for deployment: ONNX graph, NumPy weights and the policy.json spec."""

from vqloco.export.export import (
    EXPORT_FILES,
    check_agreement,
    export_policy,
    jax_forward,
    load_run_policy,
    resolve_target,
)
from vqloco.export.graph import build_onnx_model

__all__ = ["EXPORT_FILES", "build_onnx_model", "check_agreement", "export_policy", "jax_forward",
           "load_run_policy", "resolve_target"]
