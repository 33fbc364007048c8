"""``reference.npz``: a stage-1 policy's reference clips, sampled at the control rate for the robot program.

The exporter samples every clip of the run with the training env's reference sampler (interpolation,
slerp, looping-cycle shifts: vqloco.motion.sampling) at the control times k·dt, k = 0..T, and at k·dt plus
each future offset, so a runtime needs no interpolation: the task input of control step k is row k.

Arrays (C clips; for clip i, T_i + 1 rows, O = 1 + number of future offsets):

* ``names`` [C] str, ``steps`` [C] int (T_i: control steps of an episode from t = 0; looping clips are
  played for the evaluation horizon), ``loop`` [C] bool, ``control_dt`` [] s, ``offsets_s`` [O] (0 first);
* ``clip{i}.root_pos`` [T_i + 1, O, 3] m, ``clip{i}.root_quat`` [T_i + 1, O, 4], ``clip{i}.joint_pos``
  [T_i + 1, O, 12] rad: the reference at k·dt + offset, world frame;
* ``clip{i}.joint_vel`` [T_i + 1, 12] rad/s, ``clip{i}.root_lin_vel`` / ``clip{i}.root_ang_vel``
  [T_i + 1, 3] m/s, rad/s (world frame), ``clip{i}.gait`` [T_i + 1] int (vqloco.motion.GAITS): at k·dt.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from vqloco.deploy import frames

PER_CLIP = ("root_pos", "root_quat", "joint_pos", "joint_vel", "root_lin_vel", "root_ang_vel", "gait")


@dataclasses.dataclass(frozen=True)
class ClipReference:
  """One clip's sampled reference (module docstring); row k is control step k."""

  name: str
  steps: int
  loop: bool
  control_dt: float
  root_pos: np.ndarray
  root_quat: np.ndarray
  joint_pos: np.ndarray
  joint_vel: np.ndarray
  root_lin_vel: np.ndarray
  root_ang_vel: np.ndarray
  gait: np.ndarray

  @property
  def duration_s(self) -> float:
    return self.steps * self.control_dt

  def future(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(joint_pos [K, 12], root_pos [K, 3], root_quat [K, 4]) of the future targets at control step ``step``
    (clamped to the last row)."""
    k = min(max(int(step), 0), self.steps)
    return self.joint_pos[k, 1:], self.root_pos[k, 1:], self.root_quat[k, 1:]

  def pose(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(root_pos [3], root_quat [4], joint_pos [12]) of the reference at control step ``step``."""
    k = min(max(int(step), 0), self.steps)
    return self.root_pos[k, 0], self.root_quat[k, 0], self.joint_pos[k, 0]

  def body_ang_vel(self, step: int) -> np.ndarray:
    """[3] the reference root angular velocity in its body frame (MuJoCo free-joint qvel[3:6]), rad/s."""
    k = min(max(int(step), 0), self.steps)
    return frames.quat_rotate_inverse(self.root_quat[k, 0], self.root_ang_vel[k])


@dataclasses.dataclass(frozen=True)
class ReferenceTable:
  """All clips of a stage-1 export: ``table[name]`` -> :class:`ClipReference`."""

  clips: dict[str, ClipReference]
  offsets_s: np.ndarray

  @property
  def names(self) -> list[str]:
    return list(self.clips)

  def __getitem__(self, name: str) -> ClipReference:
    if name not in self.clips:
      raise ValueError(f"no clip named {name!r} in the exported references; clips: {self.names}")
    return self.clips[name]


def load_reference_table(path: str | Path) -> ReferenceTable:
  """Reads ``reference.npz``.

  Raises:
    FileNotFoundError: no such file.
    ValueError: a missing array (named).
  """
  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"stage-1 reference file not found: {path}")
  with np.load(path) as data:
    for key in ("names", "steps", "loop", "control_dt", "offsets_s"):
      if key not in data.files:
        raise ValueError(f"{path}: missing array {key!r}")
    clips = {}
    for i, name in enumerate(data["names"]):
      missing = [f"clip{i}.{k}" for k in PER_CLIP if f"clip{i}.{k}" not in data.files]
      if missing:
        raise ValueError(f"{path}: missing array(s) {missing}")
      arrays = {k: np.asarray(data[f"clip{i}.{k}"]) for k in PER_CLIP}
      clips[str(name)] = ClipReference(name=str(name), steps=int(data["steps"][i]), loop=bool(data["loop"][i]),
                                       control_dt=float(data["control_dt"]), **arrays)
    return ReferenceTable(clips=clips, offsets_s=np.asarray(data["offsets_s"]))
