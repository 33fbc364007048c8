"""The exported ``policy.onnx`` run by ONNX Runtime, with the NumPy forward's call signature."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class OnnxPolicy:
  """``policy(obs [B, N] or [N]) -> (action [B, 12] float32, code [B] int64)`` through ONNX Runtime.

  Args:
    path: the ``policy.onnx`` file.
    threads: intra-op threads (1: one core, as on a robot's control computer; 0: ONNX Runtime's default).
  """

  def __init__(self, path: str | Path, threads: int = 1):
    try:
      import onnxruntime  # noqa: PLC0415
    except ImportError as err:  # pragma: no cover - onnxruntime is a vqloco dependency
      raise RuntimeError("running policy.onnx needs onnxruntime: pip install onnxruntime") from err
    path = Path(path)
    if not path.is_file():
      raise FileNotFoundError(f"ONNX policy not found: {path}")
    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = int(threads)
    options.inter_op_num_threads = 1
    options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
    self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    (self._input,) = self.session.get_inputs()
    self.input_size = int(self._input.shape[-1])

  def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs = np.asarray(obs, np.float32)
    single = obs.ndim == 1
    obs = np.atleast_2d(obs)
    if obs.shape[-1] != self.input_size:
      raise ValueError(f"policy input must be [B, {self.input_size}], got {obs.shape}")
    action, code = self.session.run(None, {self._input.name: np.ascontiguousarray(obs)})
    return (action[0], code[0]) if single else (action, code)
