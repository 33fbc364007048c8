"""Animal keypoint trajectories (the retargeting input) and their file readers.

A :class:`KeypointClip` holds world positions of named keypoints, Z up, metres, at a fixed frame rate.
Retargeting needs the ten :data:`REQUIRED_KEYPOINTS` (pelvis, neck, the four leg roots and the four toes,
named with the robot's leg prefixes FR, FL, HR, HL); any other keypoints are carried along for plots.

Two file formats are read:

* ``dog_mocap``: the ``*_joint_pos.txt`` files of google-research/motion_imitation (the MANN dog of Zhang
  et al. 2018): one comma-separated line per frame, 81 columns = 27 keypoints x (x, y, z), metres,
  **Y up**, 60 fps. Keypoint order and names: :data:`DOG_MOCAP_KEYPOINTS` (data README section 1). The
  reader rotates +90 deg about x to Z up: (x, y, z) -> (x, -z, y).
* ``npz``: our own format for users' mocap (:func:`save_keypoint_npz` writes it):

  ==================  ==========================  ===============================================
  key                 dtype / shape               meaning
  ==================  ==========================  ===============================================
  ``positions``       float [T, K, 3]             keypoint positions, metres
  ``keypoint_names``  str [K]                     names; must include REQUIRED_KEYPOINTS
  ``fps``             float scalar                frames per second
  ``up_axis``         str scalar, optional        ``"z"`` (default) or ``"y"`` (converted as above)
  ``gait``            int [T], optional           index into vqloco GAITS per frame (else labelled)
  ``name``            str scalar, optional        clip name (default: the file stem)
  ``loop``            bool scalar, optional       whether the clip loops (default False)
  ==================  ==========================  ===============================================
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import numpy as np

from vqloco.fileio import savez_atomic
from vqloco.motion.clip import GAITS
from vqloco.validate.npz import read_npz

LEGS: tuple[str, ...] = ("FR", "FL", "HR", "HL")
LEG_ROOT_KEYPOINTS: tuple[str, ...] = tuple(f"{leg}_root" for leg in LEGS)
TOE_KEYPOINTS: tuple[str, ...] = tuple(f"{leg}_toe" for leg in LEGS)
REQUIRED_KEYPOINTS: tuple[str, ...] = ("pelvis", "neck") + LEG_ROOT_KEYPOINTS + TOE_KEYPOINTS
NUM_GAITS = len(GAITS)
MIN_FRAMES = 2

# Keypoint order of the dog_mocap *_joint_pos.txt files (data README section 1; our labels). Leg roots are
# the shoulders (6, 11) and hip joints (16, 20); toes the end sites 10, 15, 19, 23.
DOG_MOCAP_KEYPOINTS: tuple[str, ...] = (
    "pelvis", "spine", "chest", "neck", "head", "head_end",
    "FL_root", "FL_shoulder", "FL_elbow", "FL_wrist", "FL_toe",
    "FR_root", "FR_shoulder", "FR_elbow", "FR_wrist", "FR_toe",
    "HL_root", "HL_knee", "HL_hock", "HL_toe",
    "HR_root", "HR_knee", "HR_hock", "HR_toe",
    "tail", "tail1", "tail_end",
)  # fmt: skip
DOG_MOCAP_FPS = 60.0
FORMATS: tuple[str, ...] = ("dog_mocap", "npz")


def y_up_to_z_up(points: np.ndarray) -> np.ndarray:
  """Rotates [..., 3] Y-up points +90 deg about x into our Z-up world: (x, y, z) -> (x, -z, y)."""
  points = np.asarray(points)
  return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


@dataclasses.dataclass(frozen=True)
class KeypointClip:
  """Keypoint trajectories of one animal clip.

  Attributes:
    name: clip name.
    source: where it came from (a file path or "synthetic:<recipe>"); error messages name it.
    fps: frames per second.
    positions: [T, K, 3] world positions, metres, Z up.
    keypoint_names: [K] names, unique, including :data:`REQUIRED_KEYPOINTS`.
    gait: optional [T] int8 gait index per frame (vqloco GAITS); None when the source has no labels.
    loop: whether the clip is cyclic.
  """

  name: str
  source: str
  fps: float
  positions: np.ndarray
  keypoint_names: tuple[str, ...]
  gait: np.ndarray | None = None
  loop: bool = False

  def __post_init__(self):
    pos = np.asarray(self.positions, dtype=np.float64)
    object.__setattr__(self, "positions", pos)
    object.__setattr__(self, "keypoint_names", tuple(str(n) for n in self.keypoint_names))
    _validate(self)

  @property
  def num_frames(self) -> int:
    return int(self.positions.shape[0])

  @property
  def duration(self) -> float:
    """Clip length in seconds, (T - 1) / fps."""
    return (self.num_frames - 1) / self.fps

  def index(self, name: str) -> int:
    """Column of keypoint ``name``; raises ValueError naming the clip when absent."""
    if name not in self.keypoint_names:
      raise ValueError(f"{self.source}: no keypoint {name!r}; has {list(self.keypoint_names)}")
    return self.keypoint_names.index(name)

  def keypoint(self, name: str) -> np.ndarray:
    """[T, 3] trajectory of keypoint ``name``, m."""
    return self.positions[:, self.index(name)]

  def keypoints(self, names: tuple[str, ...]) -> np.ndarray:
    """[T, len(names), 3] trajectories of ``names``, m."""
    return self.positions[:, [self.index(n) for n in names]]

  def trimmed(self, start: int = 0, stop: int | None = None) -> "KeypointClip":
    """Frames [start, stop) as a new clip (same name and source)."""
    gait = None if self.gait is None else self.gait[start:stop]
    return dataclasses.replace(self, positions=self.positions[start:stop], gait=gait, loop=False)


def _validate(clip: KeypointClip) -> None:
  src, pos = clip.source, clip.positions
  if not (np.isfinite(clip.fps) and clip.fps > 0):
    raise ValueError(f"{src}: fps must be a positive number, got {clip.fps!r}")
  if pos.ndim != 3 or pos.shape[-1] != 3:
    raise ValueError(f"{src}: positions must be [T, K, 3], got shape {pos.shape}")
  if pos.shape[0] < MIN_FRAMES:
    raise ValueError(f"{src}: clip has {pos.shape[0]} frame(s); at least {MIN_FRAMES} are needed")
  if len(clip.keypoint_names) != pos.shape[1]:
    raise ValueError(
        f"{src}: {len(clip.keypoint_names)} keypoint names for {pos.shape[1]} keypoints in positions"
    )
  if len(set(clip.keypoint_names)) != len(clip.keypoint_names):
    raise ValueError(f"{src}: keypoint names are not unique: {list(clip.keypoint_names)}")
  missing = [n for n in REQUIRED_KEYPOINTS if n not in clip.keypoint_names]
  if missing:
    raise ValueError(f"{src}: required keypoint(s) {missing} missing; retargeting needs {list(REQUIRED_KEYPOINTS)}")
  bad = ~np.isfinite(pos).all(axis=(1, 2))
  if bad.any():
    frames = np.flatnonzero(bad)
    raise ValueError(f"{src}: non-finite keypoint values (NaN/inf) in {bad.sum()} frame(s), first {frames[:5].tolist()}")
  if clip.gait is not None:
    gait = np.asarray(clip.gait)
    if gait.shape != (pos.shape[0],) or gait.min() < 0 or gait.max() >= NUM_GAITS:
      raise ValueError(f"{src}: gait must be [T={pos.shape[0]}] ints in [0, {NUM_GAITS}), got shape {gait.shape}")
    object.__setattr__(clip, "gait", gait.astype(np.int8))


def _check_file(path: str | os.PathLike) -> Path:
  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"{path}: keypoint file not found")
  return path


def read_dog_mocap(path: str | os.PathLike, name: str | None = None) -> KeypointClip:
  """Reads a motion_imitation ``*_joint_pos.txt`` dog keypoint file (81 columns, Y up, 60 fps).

  Args:
    path: the file.
    name: clip name; default: the file stem without ``_joint_pos``.

  Returns:
    The clip in our Z-up world, keypoints named :data:`DOG_MOCAP_KEYPOINTS`, no gait labels.

  Raises:
    FileNotFoundError: the file does not exist.
    ValueError: (naming the file) unparsable numbers, a column count other than 81 (e.g. a keypoint
      missing), NaNs, or fewer than 2 frames.
  """
  path = _check_file(path)
  try:
    with open(path) as f:
      rows = [line for line in f.read().splitlines() if line.strip()]
    width = {len(r.rstrip().rstrip(",").split(",")) for r in rows}
    if len(width) > 1:
      raise ValueError(f"rows have different column counts {sorted(width)}")
    data = np.loadtxt(rows, delimiter=",", ndmin=2) if rows else np.zeros((0, 81))
  except ValueError as err:
    raise ValueError(f"{path}: cannot parse dog_mocap keypoints: {err}") from err
  cols = 3 * len(DOG_MOCAP_KEYPOINTS)
  if data.shape[1] != cols:
    raise ValueError(
        f"{path}: expected {cols} columns (27 keypoints x (x, y, z)), got {data.shape[1]}; "
        f"a keypoint is missing or the file is not a dog_mocap *_joint_pos.txt"
    )
  stem = path.name.removesuffix(".txt").removesuffix("_joint_pos")
  positions = y_up_to_z_up(data.reshape(len(data), len(DOG_MOCAP_KEYPOINTS), 3))
  return KeypointClip(
      name=name or stem,
      source=str(path),
      fps=DOG_MOCAP_FPS,
      positions=positions,
      keypoint_names=DOG_MOCAP_KEYPOINTS,
  )


def save_keypoint_npz(clip: KeypointClip, path: str | os.PathLike) -> None:
  """Writes ``clip`` in our keypoint ``.npz`` format (module docstring), Z up."""
  extra = {} if clip.gait is None else {"gait": clip.gait.astype(np.int8)}
  savez_atomic(
      path,
      positions=clip.positions.astype(np.float32),
      keypoint_names=np.array(clip.keypoint_names),
      fps=np.float64(clip.fps),
      up_axis=np.array("z"),
      name=np.array(clip.name),
      loop=np.bool_(clip.loop),
      **extra,
  )


def load_keypoint_npz(path: str | os.PathLike) -> KeypointClip:
  """Reads our keypoint ``.npz`` format (module docstring).

  Raises:
    FileNotFoundError: the file does not exist.
    ValueError: (naming the file) a missing key, a bad shape or up axis, a missing required keypoint,
      NaNs, or fewer than 2 frames.
  """
  data = read_npz(path, "keypoint file")
  path = Path(path)
  for key in ("positions", "keypoint_names", "fps"):
    if key not in data:
      raise ValueError(f"{path}: missing key {key!r}; a keypoint .npz needs positions, keypoint_names, fps")
  try:
    positions = np.asarray(data["positions"], dtype=np.float64)
    fps = float(np.asarray(data["fps"], dtype=np.float64).item())
  except (TypeError, ValueError) as err:
    raise ValueError(f"{path}: 'positions' must be numbers [T, K, 3] and 'fps' one number ({err})") from err
  gait = data.get("gait")
  if gait is not None and not np.issubdtype(gait.dtype, np.integer):
    raise ValueError(f"{path}: 'gait' must hold integer gait indices, got dtype {gait.dtype}")
  up = str(data.get("up_axis", "z")).lower()
  if up not in ("y", "z"):
    raise ValueError(f"{path}: up_axis must be 'y' or 'z', got {up!r}")
  if up == "y" and positions.ndim == 3 and positions.shape[-1] == 3:
    positions = y_up_to_z_up(positions)
  return KeypointClip(
      name=str(data["name"]) if "name" in data else path.stem,
      source=str(path),
      fps=fps,
      positions=positions,
      keypoint_names=tuple(np.atleast_1d(data["keypoint_names"]).tolist()),
      gait=gait,
      loop=bool(data.get("loop", False)),
  )


def detect_format(path: str | os.PathLike) -> str:
  """Guesses the keypoint format of ``path`` from its name: ``.npz`` -> npz, ``.txt`` -> dog_mocap."""
  suffix = Path(path).suffix.lower()
  if suffix == ".npz":
    return "npz"
  if suffix == ".txt":
    return "dog_mocap"
  raise ValueError(f"{path}: cannot tell the keypoint format from the name; pass format= one of {FORMATS}")


def read_keypoints(path: str | os.PathLike, format: str | None = None) -> KeypointClip:  # noqa: A002
  """Reads a keypoint clip in ``format`` (one of :data:`FORMATS`; default: :func:`detect_format`)."""
  fmt = format or detect_format(path)
  if fmt == "dog_mocap":
    return read_dog_mocap(path)
  if fmt == "npz":
    return load_keypoint_npz(path)
  raise ValueError(f"{path}: unknown keypoint format {fmt!r}; expected one of {FORMATS}")


# ------------------------------------------------------------------------------------------- analysis


@dataclasses.dataclass(frozen=True)
class ContactConfig:
  """Toe contact detection on keypoint trajectories (source units: metres, m/s).

  Attributes:
    height: a toe is in contact when less than this above its resting height, m.
    speed: ... and slower than this horizontally, m/s (galloping paws roll: stance toes reach ~1 m/s).
    stationary_speed: frames slower than this locate each toe's resting height, m/s.
    min_frames: contact or swing runs shorter than this are flipped (debounce), frames.
  """

  height: float = 0.02
  speed: float = 1.0
  stationary_speed: float = 0.2
  min_frames: int = 2


def compute_body_frames(clip: KeypointClip, neck_weight: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
  """The animal's trunk frame per frame, from its leg roots (shoulders, hips), pelvis and neck.

  x (forward) is the hind-to-front leg-root axis, blended with the pelvis-to-neck axis by
  ``neck_weight``; y (left) comes from the left-minus-right leg-root vectors (the shoulder-hip plane gives
  roll), orthogonalised; z = x cross y. The origin is the centre of the four leg roots.

  Returns:
    (centre [T, 3] m, rotation [T, 3, 3] whose columns are the body x, y, z axes in world).
  """
  roots = clip.keypoints(LEG_ROOT_KEYPOINTS)  # FR, FL, HR, HL
  fwd = _unit(roots[:, :2].mean(1) - roots[:, 2:].mean(1))
  fwd = _unit(fwd + neck_weight * _unit(clip.keypoint("neck") - clip.keypoint("pelvis")))
  left = (roots[:, 1] - roots[:, 0]) + (roots[:, 3] - roots[:, 2])
  up = _unit(np.cross(fwd, left))
  left = np.cross(up, fwd)
  return roots.mean(1), np.stack([fwd, left, up], axis=-1)


def _unit(v: np.ndarray) -> np.ndarray:
  return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def finite_difference(x: np.ndarray, fps: float) -> np.ndarray:
  """[T, ...] time derivative by central differences (one-sided at the ends), per second."""
  if len(x) < 2:
    return np.zeros_like(x)
  return np.gradient(x, 1.0 / fps, axis=0)


def toe_resting_heights(clip: KeypointClip, config: ContactConfig = ContactConfig()) -> np.ndarray:
  """[4] height of each toe keypoint when planted (median over its slow, low frames), m."""
  toes = clip.keypoints(TOE_KEYPOINTS)
  speed = np.linalg.norm(finite_difference(toes[..., :2], clip.fps), axis=-1)
  heights = np.empty(4)
  for i in range(len(LEGS)):
    z = toes[:, i, 2]
    slow = (speed[:, i] < config.stationary_speed) & (z <= np.percentile(z, 50))
    heights[i] = np.median(z[slow]) if slow.sum() >= 5 else np.percentile(z, 5)
  return heights


def detect_toe_contacts(clip: KeypointClip, config: ContactConfig = ContactConfig()) -> np.ndarray:
  """[T, 4] bool toe contacts (legs FR, FL, HR, HL): low above the toe's resting height and slow."""
  toes = clip.keypoints(TOE_KEYPOINTS)
  speed = np.linalg.norm(finite_difference(toes[..., :2], clip.fps), axis=-1)
  low = toes[..., 2] - toe_resting_heights(clip, config) < config.height
  contact = low & (speed < config.speed)
  return np.stack([debounce(contact[:, i], config.min_frames) for i in range(len(LEGS))], axis=-1)


def debounce(flags: np.ndarray, min_frames: int) -> np.ndarray:
  """[T] bool with interior runs shorter than ``min_frames`` flipped: short gaps first, then short runs."""
  out = np.asarray(flags, dtype=bool).copy()
  for value in (False, True):
    for start, stop in find_runs(out, value):
      if stop - start < min_frames and start > 0 and stop < len(out):
        out[start:stop] = not value
  return out


def find_runs(flags: np.ndarray, value: bool) -> list[tuple[int, int]]:
  """[start, stop) index pairs of the maximal runs of ``value`` in [T] bool ``flags``."""
  padded = np.concatenate([[False], flags == value, [False]]).astype(np.int8)
  edges = np.flatnonzero(np.diff(padded))
  return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


# ------------------------------------------------------------------------------------------- lying frames


@dataclasses.dataclass(frozen=True)
class LyingConfig:
  """Which frames of a clip are "lying" (dropped before retargeting, see :func:`non_lying_segments`).

  Rule: a frame is *low* when the pelvis keypoint is less than ``height`` above the floor (the lowest toe
  resting height, :func:`toe_resting_heights`). Low runs less than ``merge_gap`` apart are joined (a dog
  hovering about the threshold while it sits or lies down). A joined run lasting longer than
  ``min_duration`` is a lying segment; it is widened by ``pad`` on each side (getting down and up, while the
  legs are still folded under the body). What is left is split into segments; pieces shorter than
  ``min_segment`` are dropped. Shorter low runs (a dip, a brief crouch) are kept.

  Attributes:
    height: pelvis height below which a frame is low, m. 0.3 m is the data README's "lying" for the
      dog_mocap dog (pelvis 0.45-0.48 m when standing); set it for another animal.
    merge_gap: low runs separated by less than this are joined, s.
    min_duration: shortest (joined) low run treated as lying, s.
    pad: frames this close to a lying segment are dropped too, s (0.3 s puts the segment starts within
      about 0.1 s of the trim points of dog_clips_info.txt).
    min_segment: shortest kept segment, s.
  """

  height: float = 0.3
  merge_gap: float = 0.6
  min_duration: float = 1.0
  pad: float = 0.3
  min_segment: float = 1.0


def lying_frames(clip: KeypointClip, config: LyingConfig = LyingConfig(), contact: ContactConfig = ContactConfig()) -> np.ndarray:
  """[T] bool frames inside (padded) lying segments of ``clip`` (rule: :class:`LyingConfig`)."""
  floor = float(toe_resting_heights(clip, contact).min())
  low = clip.keypoint("pelvis")[:, 2] - floor < config.height
  for start, stop in find_runs(low, False):
    if 0 < start and stop < len(low) and (stop - start) / clip.fps < config.merge_gap:
      low[start:stop] = True
  pad = int(round(config.pad * clip.fps))
  lying = np.zeros(clip.num_frames, bool)
  for start, stop in find_runs(low, True):
    if (stop - start) / clip.fps > config.min_duration:
      lying[max(start - pad, 0) : stop + pad] = True
  return lying


def non_lying_segments(
    clip: KeypointClip, config: LyingConfig = LyingConfig(), contact: ContactConfig = ContactConfig()
) -> list[tuple[int, int]]:
  """[start, stop) frame ranges of ``clip`` outside its lying segments: the whole clip when it has none
  (however short), else the pieces left between them that last at least ``min_segment``."""
  lying = lying_frames(clip, config, contact)
  if not lying.any():
    return [(0, clip.num_frames)]
  shortest = max(config.min_segment * clip.fps, MIN_FRAMES)
  return [(start, stop) for start, stop in find_runs(lying, False) if stop - start >= shortest]


def split_lying(
    clip: KeypointClip, config: LyingConfig = LyingConfig(), contact: ContactConfig = ContactConfig()
) -> list[tuple[KeypointClip, tuple[int, int]]]:
  """``clip`` without its lying segments: [(piece, (start, stop) in ``clip``'s frames)].

  A clip without lying frames comes back whole and unrenamed; otherwise its kept pieces are named
  ``<name>_seg0``, ``<name>_seg1``, ... (possibly none: a clip that is all lying), with the source
  ``<source>[start:stop]`` (:func:`read_keypoint_source` reads it back).
  """
  segments = non_lying_segments(clip, config, contact)
  if segments == [(0, clip.num_frames)]:
    return [(clip, (0, clip.num_frames))]
  return [
      (
          dataclasses.replace(
              clip.trimmed(start, stop), name=f"{clip.name}_seg{k}", source=f"{clip.source}[{start}:{stop}]"
          ),
          (start, stop),
      )
      for k, (start, stop) in enumerate(segments)
  ]


def read_keypoint_source(source: str, format: str | None = None) -> KeypointClip:  # noqa: A002
  """Reads a clip from a ``KeypointClip.source`` string: a keypoint file, or ``<file>[start:stop]`` for a
  piece of one (:func:`split_lying`)."""
  match = re.fullmatch(r"(.*)\[(\d+):(\d+)\]", source)
  if match is None:
    return read_keypoints(source, format)
  clip = read_keypoints(match.group(1), format)
  return dataclasses.replace(clip.trimmed(int(match.group(2)), int(match.group(3))), source=source)
