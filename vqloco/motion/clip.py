"""Motion clips, the flat-array motion library and their ``.npz`` files.

A :class:`MotionClip` is one validated take of one robot (``robot``, a vqloco.robots name) in our conventions
(root pose in the world frame, Z up, (w, x, y, z) quaternions, joint angles in the robot spec's joint order and
its MJCF's signs).

A :class:`MotionLibrary` concatenates clips into flat frame arrays (MimicKit ``motion_lib`` layout: per-clip
``start_idx``, ``num_frames``, ``fps``, ``weights``) and precomputes per-frame velocities and FK foot
positions, so that vqloco.motion.sampling can look states up inside jit by index arithmetic.

Clip timing: frame i is at time i / fps and a clip lasts (T - 1) / fps. A looping clip's last frame is the
first pose of its next cycle, shifted by the cycle's root displacement and heading change.

File format (``.npz``, no pickle): arrays ``root_pos`` [N, 3], ``root_quat`` [N, 4], ``joint_pos`` [N, J],
``gait`` [N] and ``num_frames`` [C] (clips concatenated in order), plus ``metadata``: a JSON string
``{"format": "vqloco.motion_clips", "version": 1, "clips": [{"name", "source", "fps", "loop", "robot",
"weight"}]}``. A library file is a clips file; ``weight`` is optional, ``robot`` defaults to the Max (files
written before clips named their robot).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.fileio import savez_atomic
from vqloco.motion import kinematics as kin
from vqloco.motion.gaits import GAITS  # noqa: F401  (re-exported: clips carry these labels)
from vqloco.validate.npz import read_npz

FILE_FORMAT = "vqloco.motion_clips"
FILE_VERSION = 1
_QUAT_NORM_TOL = 1e-3
_foot_positions_fn = jax.jit(kin.foot_positions)


@dataclasses.dataclass(frozen=True, eq=False)  # eq on arrays is ambiguous: identity semantics
class MotionClip:
  """One motion take in vqloco conventions (NumPy arrays, validated on construction).

  Attributes:
    name: unique clip name.
    source: where the clip came from (file, generator), free text.
    fps: frames per second, > 0.
    root_pos: [T, 3] root (trunk) position in the world frame, m.
    root_quat: [T, 4] root orientation (w, x, y, z); normalised on construction.
    joint_pos: [T, J] joint angles, rad, the robot spec's joint order, its MJCF convention.
    gait: [T] int8 index into :data:`GAITS` per frame.
    loop: whether the clip is one cycle to be repeated.
    robot: the registered robot (vqloco.robots) the joint angles are for.
  """

  name: str
  source: str
  fps: float
  root_pos: np.ndarray
  root_quat: np.ndarray
  joint_pos: np.ndarray
  gait: np.ndarray
  loop: bool = False
  robot: str = robots.DEFAULT_ROBOT

  def __post_init__(self):
    where = f"MotionClip {self.name!r}"
    spec = robots.get_spec(self.robot)
    if not isinstance(self.name, str) or not self.name:
      raise ValueError(f"MotionClip name must be a non-empty string, got {self.name!r}")
    fps = float(self.fps)
    if not (np.isfinite(fps) and fps > 0):
      raise ValueError(f"{where}: fps must be finite and > 0, got {self.fps!r}")
    object.__setattr__(self, "fps", fps)
    object.__setattr__(self, "source", str(self.source))
    object.__setattr__(self, "loop", bool(self.loop))
    num = np.shape(self.root_pos)[0] if np.ndim(self.root_pos) >= 1 else 0
    for field, width in (("root_pos", 3), ("root_quat", 4), ("joint_pos", spec.num_joints)):
      value = np.asarray(getattr(self, field), dtype=np.float64)
      if value.shape != (num, width):
        raise ValueError(f"{where}: {field} must have shape [T, {width}] with T = {num}, got {value.shape}")
      bad = np.flatnonzero(~np.isfinite(value).all(axis=1))
      if bad.size:
        raise ValueError(f"{where}: {field} has non-finite values at frame {bad[0]} ({bad.size} frames)")
      object.__setattr__(self, field, value)
    if num < 2:
      raise ValueError(f"{where}: needs at least 2 frames, got {num}")
    norm = np.linalg.norm(self.root_quat, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > _QUAT_NORM_TOL)
    if bad.size:
      raise ValueError(
          f"{where}: root_quat must be unit quaternions (|q| = 1 ± {_QUAT_NORM_TOL}); frame {bad[0]} has "
          f"|q| = {norm[bad[0]]:.6f}"
      )
    object.__setattr__(self, "root_quat", self.root_quat / norm[:, None])
    gait = np.asarray(self.gait)
    if gait.shape != (num,) or not np.issubdtype(gait.dtype, np.integer):
      raise ValueError(
          f"{where}: gait must be an integer array of shape [T] = ({num},), got {gait.dtype} {gait.shape}"
      )
    bad = np.flatnonzero((gait < 0) | (gait >= len(GAITS)))
    if bad.size:
      raise ValueError(f"{where}: gait must index GAITS {GAITS}; frame {bad[0]} has {gait[bad[0]]}")
    object.__setattr__(self, "gait", gait.astype(np.int8))

  @property
  def num_frames(self) -> int:
    return int(self.root_pos.shape[0])

  @property
  def duration(self) -> float:
    """Clip length (T - 1) / fps, s."""
    return (self.num_frames - 1) / self.fps


# ------------------------------------------------------------------------------------------- velocities


def compute_cycle_transform(clip: MotionClip) -> tuple[np.ndarray, np.ndarray, float]:
  """Horizontal rigid motion of one cycle of a looping clip (zero motion for non-looping clips).

  The next cycle's frame is T(x) = end + Rz(yaw) (x - start) in the ground plane, with yaw the heading
  change from the first to the last frame.

  Returns:
    (start [3] root position of frame 0 with z = 0 m, delta [3] end - start with z = 0 m, yaw rad).
  """
  if not clip.loop:
    return np.zeros(3), np.zeros(3), 0.0
  start = clip.root_pos[0] * np.array([1.0, 1.0, 0.0])
  delta = (clip.root_pos[-1] - clip.root_pos[0]) * np.array([1.0, 1.0, 0.0])
  yaws = kin.np_yaw_of_quat(clip.root_quat[[0, -1]])
  return start, delta, float(np.angle(np.exp(1j * (yaws[1] - yaws[0]))))


def _rot_z(yaw: float) -> np.ndarray:
  c, s = np.cos(yaw), np.sin(yaw)
  return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _neighbours(clip: MotionClip):
  """Previous/next frame of every frame, with the time span between them (one-sided at open ends)."""
  num, dt = clip.num_frames, 1.0 / clip.fps
  idx = np.arange(num)
  prev, nxt = np.maximum(idx - 1, 0), np.minimum(idx + 1, num - 1)
  pos_p, pos_n = clip.root_pos[prev].copy(), clip.root_pos[nxt].copy()
  quat_p, quat_n = clip.root_quat[prev].copy(), clip.root_quat[nxt].copy()
  joint_p, joint_n = clip.joint_pos[prev].copy(), clip.joint_pos[nxt].copy()
  span = (nxt - prev) * dt
  if clip.loop and num >= 3:
    start, delta, yaw = compute_cycle_transform(clip)
    fwd, back = _rot_z(yaw), _rot_z(-yaw)
    # Frame 0's predecessor is T^-1(frame T-2); frame T-1's successor is T(frame 1).
    pos_p[0] = start + back @ (clip.root_pos[-2] - start - delta)
    pos_n[-1] = start + delta + fwd @ (clip.root_pos[1] - start)
    quat_p[0] = kin.np_quat_multiply(kin.np_quat_from_yaw(-yaw), clip.root_quat[-2])
    quat_n[-1] = kin.np_quat_multiply(kin.np_quat_from_yaw(yaw), clip.root_quat[1])
    joint_p[0], joint_n[-1] = clip.joint_pos[-2], clip.joint_pos[1]
    span[0] = span[-1] = 2 * dt
  return (pos_p, pos_n), (quat_p, quat_n), (joint_p, joint_n), span


def compute_clip_velocities(clip: MotionClip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """Finite-difference velocities of every frame, within the clip (central inside, one-sided at open ends,
  wrapped through the cycle transform for looping clips).

  Returns:
    (joint_vel [T, J] rad/s, root_lin_vel [T, 3] world m/s, root_ang_vel [T, 3] world rad/s).
  """
  (pos_p, pos_n), (quat_p, quat_n), (joint_p, joint_n), span = _neighbours(clip)
  joint_vel = (joint_n - joint_p) / span[:, None]
  lin_vel = (pos_n - pos_p) / span[:, None]
  rel = kin.np_quat_multiply(quat_n, quat_p * np.array([1.0, -1.0, -1.0, -1.0]))  # world: prev -> next
  ang_vel = kin.np_quat_to_rotvec(rel) / span[:, None]
  return joint_vel, lin_vel, ang_vel


# ------------------------------------------------------------------------------------------- library


@struct.dataclass
class MotionLibrary:
  """All clips concatenated into flat frame arrays (jnp), with per-clip index data. A pytree: pass it to
  jitted functions as an argument or close over it.

  Frame arrays ([N, ...], N = total frames):
    root_pos [N, 3] m, root_quat [N, 4] (w, x, y, z), joint_pos [N, J] rad, gait [N] int32 GAITS index,
    joint_vel [N, J] rad/s, root_lin_vel [N, 3] world m/s, root_ang_vel [N, 3] world rad/s,
    foot_pos [N, 4, 3] world foot sphere centres by FK, m, frame_clip [N] int32 clip of each frame.
  Clip arrays ([C, ...]):
    start_idx [C] int32, num_frames [C] int32, fps [C], duration [C] = (num_frames - 1) / fps s,
    loop [C] bool, weights [C] (sum 1), cycle_start [C, 3], cycle_delta [C, 3] m and cycle_yaw [C] rad
    (see :func:`compute_cycle_transform`; zeros for non-looping clips).
  Static: names [C], sources [C], robot (the registered robot of every clip).
  """

  root_pos: jnp.ndarray
  root_quat: jnp.ndarray
  joint_pos: jnp.ndarray
  gait: jnp.ndarray
  joint_vel: jnp.ndarray
  root_lin_vel: jnp.ndarray
  root_ang_vel: jnp.ndarray
  foot_pos: jnp.ndarray
  frame_clip: jnp.ndarray
  start_idx: jnp.ndarray
  num_frames: jnp.ndarray
  fps: jnp.ndarray
  duration: jnp.ndarray
  loop: jnp.ndarray
  weights: jnp.ndarray
  cycle_start: jnp.ndarray
  cycle_delta: jnp.ndarray
  cycle_yaw: jnp.ndarray
  names: tuple[str, ...] = struct.field(pytree_node=False)
  sources: tuple[str, ...] = struct.field(pytree_node=False)
  robot: str = struct.field(pytree_node=False, default=robots.DEFAULT_ROBOT)

  @property
  def num_clips(self) -> int:
    return len(self.names)

  @property
  def total_frames(self) -> int:
    return int(self.root_pos.shape[0])

  def clip_index(self, name: str) -> int:
    """Index of the clip called ``name``; raises ValueError when there is none."""
    if name not in self.names:
      raise ValueError(f"motion library has no clip {name!r}; it has {list(self.names)}")
    return self.names.index(name)

  def clip(self, i: int) -> MotionClip:
    """Clip ``i`` back as a :class:`MotionClip` (float32 precision of the library)."""
    if not 0 <= i < self.num_clips:
      raise ValueError(f"clip index {i} out of range for a library of {self.num_clips} clips")
    s = slice(int(self.start_idx[i]), int(self.start_idx[i]) + int(self.num_frames[i]))
    return MotionClip(
        name=self.names[i],
        source=self.sources[i],
        fps=float(self.fps[i]),
        root_pos=np.asarray(self.root_pos[s], np.float64),
        root_quat=np.asarray(self.root_quat[s], np.float64),
        joint_pos=np.asarray(self.joint_pos[s], np.float64),
        gait=np.asarray(self.gait[s]).astype(np.int8),
        loop=bool(self.loop[i]),
        robot=self.robot,
    )

  def clips(self) -> list[MotionClip]:
    return [self.clip(i) for i in range(self.num_clips)]

  @classmethod
  def from_clips(
      cls,
      clips: Sequence[MotionClip],
      robot: robot_lib.RobotModel,
      weights: Sequence[float] | np.ndarray | None = None,
  ) -> "MotionLibrary":
    """Concatenates ``clips`` and precomputes velocities and FK foot positions.

    Args:
      clips: one or more clips with unique names.
      robot: the robot whose MJCF gives the foot positions; every clip must be for it.
      weights: [C] non-negative sampling weights (default uniform), normalised to sum 1.
    """
    clips = list(clips)
    if not clips:
      raise ValueError("MotionLibrary.from_clips needs at least one clip")
    others = sorted({f"{c.name} ({c.robot})" for c in clips if c.robot != robot.spec.name})
    if others:
      raise ValueError(f"MotionLibrary.from_clips: clips {others[:5]} are for another robot than "
                       f"{robot.spec.name!r}; retarget the source motion to it (vqloco retarget --robot)")
    names = [c.name for c in clips]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
      raise ValueError(f"MotionLibrary.from_clips: clip names must be unique, repeated: {duplicates}")
    weights = _check_weights(weights, len(clips))
    vel = [compute_clip_velocities(c) for c in clips]
    cycles = [compute_cycle_transform(c) for c in clips]
    num_frames = np.array([c.num_frames for c in clips])
    fps = np.array([c.fps for c in clips])
    cat = lambda f: np.concatenate([getattr(c, f) for c in clips])  # noqa: E731
    root_pos, root_quat, joint_pos = cat("root_pos"), cat("root_quat"), cat("joint_pos")
    fk = kin.make_forward_kinematics(robot)
    f32 = lambda x: jnp.asarray(x, dtype=jnp.float32)  # noqa: E731
    return cls(
        root_pos=f32(root_pos),
        root_quat=f32(root_quat),
        joint_pos=f32(joint_pos),
        gait=jnp.asarray(cat("gait"), dtype=jnp.int32),
        joint_vel=f32(np.concatenate([v[0] for v in vel])),
        root_lin_vel=f32(np.concatenate([v[1] for v in vel])),
        root_ang_vel=f32(np.concatenate([v[2] for v in vel])),
        foot_pos=_foot_positions_fn(fk, f32(root_pos), f32(root_quat), f32(joint_pos)),
        frame_clip=jnp.asarray(np.repeat(np.arange(len(clips)), num_frames), dtype=jnp.int32),
        start_idx=jnp.asarray(np.cumsum(num_frames) - num_frames, dtype=jnp.int32),
        num_frames=jnp.asarray(num_frames, dtype=jnp.int32),
        fps=f32(fps),
        duration=f32((num_frames - 1) / fps),
        loop=jnp.asarray([c.loop for c in clips]),
        weights=f32(weights),
        cycle_start=f32(np.stack([c[0] for c in cycles])),
        cycle_delta=f32(np.stack([c[1] for c in cycles])),
        cycle_yaw=f32([c[2] for c in cycles]),
        names=tuple(names),
        sources=tuple(c.source for c in clips),
        robot=robot.spec.name,
    )

  def save(self, path: str | Path) -> Path:
    """Writes the library as a clips ``.npz`` (with weights) to ``path``."""
    return save_clips(path, self.clips(), weights=np.asarray(self.weights))

  @classmethod
  def load(cls, path: str | Path, robot: robot_lib.RobotModel) -> "MotionLibrary":
    """Reads a clips ``.npz`` (weights default to uniform when the file has none)."""
    clips, weights = read_clips_file(path)
    return cls.from_clips(clips, robot, weights)


def _check_weights(weights, num_clips: int) -> np.ndarray:
  if weights is None:
    return np.full(num_clips, 1.0 / num_clips)
  weights = np.asarray(weights, dtype=np.float64)
  if weights.shape != (num_clips,) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
    raise ValueError(f"weights must be {num_clips} finite values >= 0, got {weights!r}")
  if weights.sum() <= 0:
    raise ValueError(f"weights must not all be zero, got {weights!r}")
  return weights / weights.sum()


# ------------------------------------------------------------------------------------------- files


def save_clips(
    path: str | Path, clips: Sequence[MotionClip], weights: Sequence[float] | np.ndarray | None = None
) -> Path:
  """Writes clips (and optional per-clip weights) to one ``.npz`` file; returns its path."""
  clips = list(clips)
  if not clips:
    raise ValueError(f"{path}: nothing to save, no clips given")
  path = Path(path)
  if path.suffix != ".npz":
    raise ValueError(f"{path}: clip files must end in .npz")
  entries = [{"name": c.name, "source": c.source, "fps": c.fps, "loop": c.loop, "robot": c.robot} for c in clips]
  if weights is not None:
    for entry, w in zip(entries, _check_weights(weights, len(clips))):
      entry["weight"] = float(w)
  metadata = {"format": FILE_FORMAT, "version": FILE_VERSION, "clips": entries}
  savez_atomic(
      path,
      metadata=np.array(json.dumps(metadata)),
      num_frames=np.array([c.num_frames for c in clips], dtype=np.int64),
      root_pos=np.concatenate([c.root_pos for c in clips]),
      root_quat=np.concatenate([c.root_quat for c in clips]),
      joint_pos=np.concatenate([c.joint_pos for c in clips]),
      gait=np.concatenate([c.gait for c in clips]),
  )
  return path


_ARRAYS = ("metadata", "num_frames", "root_pos", "root_quat", "joint_pos", "gait")


def read_clips_file(path: str | Path) -> tuple[list[MotionClip], np.ndarray | None]:
  """Reads a clips ``.npz``: (clips, weights [C] or None when the file stores none)."""
  arrays = read_npz(path, "motion clips file")
  path = Path(path)
  missing = [k for k in _ARRAYS if k not in arrays]
  if missing:
    raise ValueError(f"{path}: clips file is missing arrays {missing} (expected {list(_ARRAYS)})")
  try:
    metadata = json.loads(str(arrays["metadata"]))
  except json.JSONDecodeError as err:
    raise ValueError(f"{path}: metadata is not valid JSON: {err}") from err
  if not isinstance(metadata, dict) or metadata.get("format") != FILE_FORMAT:
    raise ValueError(f"{path}: metadata format must be {FILE_FORMAT!r}")
  entries, counts = metadata.get("clips"), arrays["num_frames"]
  if counts.ndim != 1 or not np.issubdtype(counts.dtype, np.integer) or np.any(counts < 0):
    raise ValueError(f"{path}: num_frames must be a 1-D array of frame counts >= 0, got {counts.dtype} "
                     f"{counts.shape}")
  if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries) or len(entries) != len(counts):
    got = f"{len(entries)} entries" if isinstance(entries, list) else type(entries).__name__
    raise ValueError(f"{path}: metadata 'clips' must list one object per clip, got {got} for {len(counts)} clips")
  for key in _ARRAYS[2:]:
    if arrays[key].ndim < 1:
      raise ValueError(f"{path}: {key} must be an array of frames, got a scalar")
  if int(counts.sum()) != len(arrays["root_pos"]):
    raise ValueError(
        f"{path}: num_frames sums to {int(counts.sum())} but root_pos has {len(arrays['root_pos'])} rows"
    )
  clips, stops = [], np.cumsum(counts)
  for entry, stop, count in zip(entries, stops, counts):
    s = slice(int(stop - count), int(stop))
    try:
      clips.append(
          MotionClip(
              name=entry["name"],
              source=entry.get("source", str(path)),
              fps=entry["fps"],
              root_pos=arrays["root_pos"][s],
              root_quat=arrays["root_quat"][s],
              joint_pos=arrays["joint_pos"][s],
              gait=arrays["gait"][s],
              loop=entry.get("loop", False),
              robot=entry.get("robot", robots.DEFAULT_ROBOT),
          )
      )
    except (KeyError, TypeError) as err:
      raise ValueError(f"{path}: clip metadata entry {entry!r} is incomplete or malformed "
                       f"({type(err).__name__}: {err})") from err
    except ValueError as err:
      raise ValueError(f"{path}: {err}") from err
  has_weights = all("weight" in e for e in entries)
  try:
    weights = np.array([e["weight"] for e in entries], dtype=np.float64) if has_weights else None
  except (TypeError, ValueError) as err:
    raise ValueError(f"{path}: clip weights must be numbers ({err})") from err
  return clips, weights


def load_clip(path: str | Path) -> MotionClip:
  """Reads a ``.npz`` that holds exactly one clip."""
  clips, _ = read_clips_file(path)
  if len(clips) != 1:
    raise ValueError(f"{path}: expected a single clip, the file holds {len(clips)}")
  return clips[0]
