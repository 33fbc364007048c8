"""Retargeting animal keypoints to the robot: scaled root motion, pinned foot targets, batched IK, report.

Pipeline (one :class:`~vqloco.motion.keypoints.KeypointClip` -> one robot ``MotionClip``; :func:`retarget_files`
first splits dog_mocap clips into their non-lying segments, :func:`~vqloco.motion.keypoints.split_lying`):

1. **Root.** The animal's trunk frame comes from its leg roots, pelvis and neck
   (:func:`~vqloco.motion.keypoints.compute_body_frames`: heading from the body axis, roll and pitch from
   the shoulder-hip plane); its neutral pitch (median while standing) is removed. The root is the
   leg-root centre, scaled by the leg ratio about the floor (strides and speeds shrink with the legs) and
   started at x = y = 0.
2. **Morphology scaling** (:class:`Scaling`, :func:`estimate_scaling`, overridable): ``leg_ratio`` =
   robot hip height above the floor in the home pose / animal leg-root height above the floor while
   standing; ``body_length_ratio`` = robot hip span / animal leg-root span (reported: each foot is
   anchored to its own hip, which absorbs a different body length).
3. **Flight** (no toe in contact for ``min_flight_frames``): the root is refitted to a ballistic arc with
   the true g between take-off and touch-down; scaling lengths but not time would otherwise give r g.
4. **Foot targets.** Each toe's offset from its leg root (heading frame) minus its standing offset is
   scaled by the leg ratio and added to the robot's standing foot offset from its hip. Stance toes
   (:func:`~vqloco.motion.keypoints.detect_toe_contacts`) are pinned on the ground (z = foot radius) at the
   run's mean position: no skating, no penetration. Swing targets blend continuously into the pins and
   stay above the ground.
5. **IK** (:func:`vqloco.motion.ik.make_ik_solver`): projected damped Gauss-Newton on our MJCF's FK over
   all frames at once, minimising the named :class:`~vqloco.motion.ik.IKWeights` costs (foot position,
   joint-limit margin, smoothness, closeness to the home pose, feet below the floor) inside the MJCF joint
   ranges.
6. **Report** (:func:`compute_report`): foot error, limit violations, skating, penetration, footfall
   agreement between source toes and robot feet, root height and speed ranges, solve time.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

import mujoco
import numpy as np

from vqloco import robot as robot_lib
from vqloco.fileio import write_text_atomic
from vqloco.motion import clip as clip_lib
from vqloco.motion import ik as ik_lib
from vqloco.motion import keypoints as kp_lib
from vqloco.motion import kinematics as kin
from vqloco.motion import labels as labels_lib
from vqloco.motion.ik import IKConfig, IKWeights, RobotLegs  # noqa: F401  (re-exported: part of this API)
from vqloco.validate import keypoints as keypoint_checks

# ------------------------------------------------------------------------------------------- configs


@dataclasses.dataclass(frozen=True)
class RetargetConfig:
  """How keypoints become robot motion.

  Attributes:
    weights: IK cost weights.
    ik: IK solver settings.
    contact: toe contact detection on the source keypoints (source units).
    neck_weight: weight of the pelvis-to-neck axis in the body forward axis (0: leg roots only).
    leg_ratio: override of the estimated animal-to-robot leg length ratio (None: estimate it).
    height_offset: added to the robot root height, m.
    min_hip_height: the root is raised where a hip would be lower than this, m (0: off, the default).
      A lying dog folds its legs under its body in ways the robot's knee range does not allow, so the
      robot's knees go into the floor there (see the report's knee_penetration_mm); 0.12 m halves that
      depth but lifts lying frames above the 0.2 m "sit" label height.
    ballistic_flight: refit the root to a ballistic arc (true g) in flight phases.
    min_flight_frames: shortest all-feet-off run treated as flight, frames.
    gravity: m/s^2.
  """

  weights: IKWeights = dataclasses.field(default_factory=IKWeights)
  ik: IKConfig = dataclasses.field(default_factory=IKConfig)
  contact: kp_lib.ContactConfig = dataclasses.field(default_factory=kp_lib.ContactConfig)
  neck_weight: float = 0.2
  leg_ratio: float | None = None
  height_offset: float = 0.0
  min_hip_height: float = 0.0
  ballistic_flight: bool = True
  min_flight_frames: int = 3
  gravity: float = 9.81


@dataclasses.dataclass(frozen=True)
class Scaling:
  """Animal-to-robot morphology mapping of one clip (source lengths in m).

  Attributes:
    leg_ratio: robot / animal leg (hip height) ratio; scales root motion and toe offsets.
    body_length_ratio: robot hip span / animal leg-root span (reported).
    height_offset: added to the robot root height, m.
    pitch_offset: the animal's neutral trunk pitch (nose up > 0), removed from the root, rad.
    neutral_toe: [4, 3] the animal's standing toe offset from its leg root, heading frame, m.
  """

  leg_ratio: float
  body_length_ratio: float
  height_offset: float
  pitch_offset: float
  neutral_toe: np.ndarray

  def to_dict(self) -> dict:
    return {k: np.round(np.asarray(v), 5).tolist() for k, v in dataclasses.asdict(self).items()}


# ------------------------------------------------------------------------------------------- root and targets


class FootTargets(NamedTuple):
  """Everything the IK needs for one clip, in the robot's world (m).

  root_pos [T, 3], root_rot [T, 3, 3] (columns: trunk axes), root_quat [T, 4] (w, x, y, z); scaled
  [T, 4, 3] the source toes mapped onto the robot (before pinning); targets [T, 4, 3] the IK foot-centre
  targets (stance pinned, swing blended); contact [T, 4] source toe contacts; flight [T] frames refitted
  as ballistic; floor_height the source floor z, m; scaling the mapping used.
  """

  root_pos: np.ndarray
  root_rot: np.ndarray
  root_quat: np.ndarray
  scaled: np.ndarray
  targets: np.ndarray
  contact: np.ndarray
  flight: np.ndarray
  floor_height: float
  scaling: Scaling


def _heading_rotation(rot: np.ndarray) -> np.ndarray:
  """[T, 3, 3] yaw-only rotations with the heading of [T, 3, 3] body rotations (x axis on the ground)."""
  yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
  c, s, z, o = np.cos(yaw), np.sin(yaw), np.zeros_like(yaw), np.ones_like(yaw)
  return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _pitch_matrix(angle: float) -> np.ndarray:
  c, s = np.cos(angle), np.sin(angle)
  return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _matrix_to_quat(rot: np.ndarray) -> np.ndarray:
  """[T, 3, 3] rotation matrices to [T, 4] (w, x, y, z) unit quaternions with w >= 0 (MuJoCo C)."""
  quat = np.empty((len(rot), 4))
  for t, m in enumerate(rot):
    mujoco.mju_mat2Quat(quat[t], m.reshape(9))
  return np.where(quat[:, :1] < 0, -quat, quat)


class _Standing(NamedTuple):
  """Per-clip samples of the standing frames that :func:`estimate_scaling` pools."""

  rel: list  # per leg [n_i, 3] toe - leg root, heading frame, m
  height: list  # per leg [n_i] leg-root height above the floor, m
  pitch: np.ndarray  # [n] trunk pitch of frames with all feet down, rad
  span: np.ndarray  # [T] leg-root span, m


def _standing_samples(kp: kp_lib.KeypointClip, config: RetargetConfig) -> _Standing:
  contact = kp_lib.detect_toe_contacts(kp, config.contact)
  centre, rot = kp_lib.compute_body_frames(kp, config.neck_weight)
  roots, toes = kp.keypoints(kp_lib.LEG_ROOT_KEYPOINTS), kp.keypoints(kp_lib.TOE_KEYPOINTS)
  floor = float(kp_lib.toe_resting_heights(kp, config.contact).min())
  height = centre[:, 2] - floor
  supported = contact.sum(axis=1) >= 2
  upright = height > 0.75 * np.percentile(height[supported] if supported.any() else height, 95)
  rel = np.einsum("tji,tkj->tki", _heading_rotation(rot), toes - roots)
  refs = [(contact[:, i] & upright) if (contact[:, i] & upright).sum() >= 3 else upright for i in range(len(kp_lib.LEGS))]
  still = contact.all(axis=1) & upright
  pitch = np.arcsin(np.clip(rot[:, 2, 0], -1.0, 1.0))
  return _Standing(
      rel=[rel[ref, i] for i, ref in enumerate(refs)],
      height=[roots[ref, i, 2] - floor for i, ref in enumerate(refs)],
      pitch=pitch[still] if still.sum() >= 3 else pitch[upright],
      span=np.linalg.norm(roots[:, :2].mean(1) - roots[:, 2:].mean(1), axis=-1),
  )


def estimate_scaling(
    clips: Sequence[kp_lib.KeypointClip], legs: RobotLegs, config: RetargetConfig = RetargetConfig()
) -> Scaling:
  """Estimates one :class:`Scaling` from the standing frames of ``clips`` (one animal: samples pooled).

  Standing frames of a toe: in contact, with the leg-root centre above 75 % of its 95th-percentile height
  over the clip's frames with two or more feet down (this drops lying, sitting and flight); all upright
  frames when the toe never touches down there.
  ``config.leg_ratio`` and ``config.height_offset`` override the estimate.
  """
  samples = [_standing_samples(kp, config) for kp in clips]
  rel = [np.concatenate([s.rel[i] for s in samples]) for i in range(len(kp_lib.LEGS))]
  heights = [np.median(np.concatenate([s.height[i] for s in samples])) for i in range(len(kp_lib.LEGS))]
  return Scaling(
      leg_ratio=float(config.leg_ratio or legs.hip_height / np.mean(heights)),
      body_length_ratio=float(legs.hip_span / np.median(np.concatenate([s.span for s in samples]))),
      height_offset=float(config.height_offset),
      pitch_offset=float(np.median(np.concatenate([s.pitch for s in samples]))),
      neutral_toe=np.stack([np.median(r, axis=0) for r in rel]),
  )


def _ballistic_root(root_pos: np.ndarray, contact: np.ndarray, fps: float, config: RetargetConfig):
  """Refits the root in flight runs (no contact, >= min_flight_frames, inside the clip) to a ballistic
  arc through the last stance frame before and the first after. Returns (root_pos [T, 3], flight [T])."""
  root_pos, flight = root_pos.copy(), np.zeros(len(root_pos), bool)
  if not config.ballistic_flight:
    return root_pos, flight
  for start, stop in kp_lib.find_runs(~contact.any(axis=1), True):
    if stop - start < config.min_flight_frames or start == 0 or stop == len(root_pos):
      continue
    k0, k1 = start - 1, stop
    dur, tau = (k1 - k0) / fps, (np.arange(start, stop) - k0) / fps
    p0, p1 = root_pos[k0], root_pos[k1]
    root_pos[start:stop] = p0 + (p1 - p0) * (tau / dur)[:, None]
    root_pos[start:stop, 2] += 0.5 * config.gravity * tau * (dur - tau)
    flight[start:stop] = True
  return root_pos, flight


def _smoothstep(x: np.ndarray) -> np.ndarray:
  x = np.clip(x, 0.0, 1.0)
  return x * x * (3 - 2 * x)


def _pin_and_blend(raw: np.ndarray, contact: np.ndarray, foot_radius: float, z_frames: int = 3) -> np.ndarray:
  """[T, 4, 3] targets: stance runs pinned at their mean xy on the ground; swing runs offset by the pin
  corrections at their two ends, blended by a smoothstep across the swing in xy and over ``z_frames``
  frames at each end in z (so lifted feet clear the ground as soon as the source toe does); all targets
  kept at or above the ground."""
  out, num = raw.copy(), len(raw)
  for i in range(len(kp_lib.LEGS)):
    fix = np.zeros((num, 3))
    for start, stop in kp_lib.find_runs(contact[:, i], True):
      fix[start:stop] = np.append(raw[start:stop, i, :2].mean(0), foot_radius) - raw[start:stop, i]
    for start, stop in kp_lib.find_runs(contact[:, i], False):
      before = fix[start - 1] if start > 0 else np.zeros(3)
      after = fix[stop] if stop < num else np.zeros(3)
      u = np.arange(start, stop)
      s = _smoothstep((u - start + 1) / (stop - start + 1))[:, None]
      if start == 0 or stop == num:  # open end: hold the one correction there is
        s = np.full_like(s, 1.0 if start == 0 else 0.0)
      fix[start:stop, :2] = (1 - s) * before[:2] + s * after[:2]
      w_before = 0.0 if start == 0 else 1 - _smoothstep((u - start + 1) / (z_frames + 1))
      w_after = 0.0 if stop == num else 1 - _smoothstep((stop - u) / (z_frames + 1))
      fix[start:stop, 2] = w_before * before[2] + w_after * after[2]
    out[:, i] = raw[:, i] + fix
  out[..., 2] = np.maximum(out[..., 2], foot_radius)
  return out


def compute_foot_targets(
    kp: kp_lib.KeypointClip, legs: RobotLegs, scaling: Scaling, config: RetargetConfig = RetargetConfig()
) -> FootTargets:
  """Maps a keypoint clip onto the robot: root pose, scaled toes and the pinned IK foot targets."""
  contact = kp_lib.detect_toe_contacts(kp, config.contact)
  floor = float(kp_lib.toe_resting_heights(kp, config.contact).min())
  r = scaling.leg_ratio
  centre, rot = kp_lib.compute_body_frames(kp, config.neck_weight)
  rot = rot @ _pitch_matrix(scaling.pitch_offset)
  root = r * (centre - np.array([0.0, 0.0, floor]))
  root[:, :2] -= root[0, :2]
  root[:, 2] += scaling.height_offset
  hips_z = root[:, 2:] + np.einsum("tij,kj->tki", rot, legs.hips)[..., 2]
  root[:, 2] += np.maximum(config.min_hip_height - hips_z.min(axis=1), 0.0)
  root, flight = _ballistic_root(root, contact, kp.fps, config)
  heading = _heading_rotation(rot)
  toes, roots = kp.keypoints(kp_lib.TOE_KEYPOINTS), kp.keypoints(kp_lib.LEG_ROOT_KEYPOINTS)
  offset = legs.neutral_feet + r * (np.einsum("tji,tkj->tki", heading, toes - roots) - scaling.neutral_toe)
  hips = root[:, None] + np.einsum("tij,kj->tki", rot, legs.hips)
  scaled = hips + np.einsum("tij,tkj->tki", heading, offset)
  return FootTargets(
      root_pos=root,
      root_rot=rot,
      root_quat=_matrix_to_quat(rot),
      scaled=scaled,
      targets=_pin_and_blend(scaled, contact, legs.foot_radius),
      contact=contact,
      flight=flight,
      floor_height=floor,
      scaling=scaling,
  )


# ------------------------------------------------------------------------------------------- report


def robot_foot_contacts(feet: np.ndarray, fps: float, foot_radius: float, scale: float, config: kp_lib.ContactConfig) -> np.ndarray:
  """[T, 4] robot foot contacts from world foot centres [T, 4, 3]: the source rule with lengths scaled."""
  speed = np.linalg.norm(kp_lib.finite_difference(feet[..., :2], fps), axis=-1)
  contact = (feet[..., 2] - foot_radius < scale * config.height) & (speed < scale * config.speed)
  return np.stack([kp_lib.debounce(contact[:, i], config.min_frames) for i in range(len(kp_lib.LEGS))], axis=-1)


def compute_report(
    feet: np.ndarray,
    q: np.ndarray,
    ft: FootTargets,
    legs: RobotLegs,
    fps: float,
    solve_s: float,
    contact_config: kp_lib.ContactConfig = kp_lib.ContactConfig(),
    knee_heights: np.ndarray | None = None,
) -> dict:
  """Quality numbers of one retargeted clip.

  Args:
    feet: [T, 4, 3] robot foot centres by FK, world, m.
    q: [T, J] joint angles, rad.
    ft: the clip's targets (root, source contacts, scaling).
    legs: robot leg geometry (foot radius, joint ranges).
    fps: frame rate.
    solve_s: IK wall time, s.
    contact_config: source contact rule (robot contacts use it with lengths scaled by the leg ratio).
    knee_heights: optional [T, 4] knee-hinge heights above the floor, m (adds knee_penetration_mm).

  Returns:
    JSON-ready dict: frames, fps, foot_error_mm_mean/max (robot feet vs IK targets),
    source_toe_error_mm_mean (vs the scaled source toes before pinning), joint_limit_violations
    (frame-joint pairs outside the MJCF range), skate_mm_per_s (mean horizontal robot foot speed while the
    source toe is planted), penetration_mm (deepest foot sphere below the floor), footfall_agreement
    (fraction of frame-foot pairs whose robot contact equals the source contact), footfall_agreement_frames
    (fraction of frames with all four equal), stance_fraction, flight_frames, root_height_m [min, max],
    root_speed_mps [min, max] (horizontal), solve_s, floor_height_m (source), scaling, and with
    ``knee_heights`` knee_penetration_mm (deepest knee hinge below the floor: the robot cannot fold its
    legs under a lying dog's body, so its knees go into the floor there).
  """
  err = np.linalg.norm(feet - ft.targets, axis=-1) * 1e3
  robot_contact = robot_foot_contacts(feet, fps, legs.foot_radius, ft.scaling.leg_ratio, contact_config)
  planted = ft.contact[1:] & ft.contact[:-1]
  slide = np.linalg.norm(np.diff(feet[..., :2], axis=0), axis=-1) * fps * 1e3
  speed = np.linalg.norm(kp_lib.finite_difference(ft.root_pos[:, :2], fps), axis=-1)
  same = robot_contact == ft.contact
  return {
      "frames": int(len(q)),
      "fps": float(fps),
      "foot_error_mm_mean": float(err.mean()),
      "foot_error_mm_max": float(err.max()),
      "source_toe_error_mm_mean": float((np.linalg.norm(feet - ft.scaled, axis=-1) * 1e3).mean()),
      "joint_limit_violations": int(((q < legs.lower - 1e-6) | (q > legs.upper + 1e-6)).sum()),
      "skate_mm_per_s": float(slide[planted].mean()) if planted.any() else 0.0,
      "penetration_mm": float(max(0.0, (legs.foot_radius - feet[..., 2]).max()) * 1e3),
      "footfall_agreement": float(same.mean()),
      "footfall_agreement_frames": float(same.all(axis=1).mean()),
      "stance_fraction": float(ft.contact.mean()),
      "flight_frames": int(ft.flight.sum()),
      "root_height_m": [float(ft.root_pos[:, 2].min()), float(ft.root_pos[:, 2].max())],
      "root_speed_mps": [float(speed.min()), float(speed.max())],
      "solve_s": float(solve_s),
      "floor_height_m": float(ft.floor_height),
      "scaling": ft.scaling.to_dict(),
      **({} if knee_heights is None else {"knee_penetration_mm": float(max(0.0, -knee_heights.min()) * 1e3)}),
  }


# ------------------------------------------------------------------------------------------- API


@dataclasses.dataclass(frozen=True)
class Retargeter:
  """A robot, its FK and leg geometry, a config, the compiled IK solver and a compiled world-FK of the
  feet (kinematics.foot_positions, chunked like the IK) for the report (build with make_retargeter)."""

  robot: robot_lib.RobotModel
  fk: kin.ForwardKinematics
  legs: RobotLegs
  config: RetargetConfig
  solve: Callable[..., np.ndarray]
  feet_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]



def make_retargeter(
    robot: robot_lib.RobotModel | None = None, config: RetargetConfig | None = None
) -> Retargeter:
  """Builds a :class:`Retargeter` for ``robot`` (default: vqloco.robot.make_robot())."""
  robot = robot or robot_lib.make_robot()
  config = config or RetargetConfig()
  fk = kin.make_forward_kinematics(robot)
  return Retargeter(
      robot=robot,
      fk=fk,
      legs=ik_lib.make_robot_legs(robot, fk),
      config=config,
      solve=ik_lib.make_ik_solver(robot, config.weights, config.ik, fk),
      feet_fn=ik_lib.make_feet_fn(fk, config.ik.chunk_frames),
  )


class RetargetResult(NamedTuple):
  """clip: the robot MotionClip; report: its quality dict; targets: the FootTargets; feet [T, 4, 3] m."""

  clip: clip_lib.MotionClip
  report: dict
  targets: FootTargets
  feet: np.ndarray


def solve_targets(retargeter: Retargeter, ft: FootTargets) -> tuple[np.ndarray, float]:
  """IK of one clip's targets: (q [T, J] rad, solve wall time s)."""
  rot = ft.root_rot
  local = np.einsum("tji,tkj->tki", rot, ft.targets - ft.root_pos[:, None])
  start = time.perf_counter()
  q = retargeter.solve(local, up=rot[:, 2], lift=ft.root_pos[:, 2] - retargeter.legs.foot_radius)
  return q, time.perf_counter() - start


def retarget_clip(
    retargeter: Retargeter,
    kp: kp_lib.KeypointClip,
    scaling: Scaling | None = None,
    name: str | None = None,
) -> RetargetResult:
  """Retargets one keypoint clip.

  Args:
    retargeter: from :func:`make_retargeter`.
    kp: the source keypoints.
    scaling: the morphology mapping (default: :func:`estimate_scaling` of this clip alone).
    name: clip name (default ``kp.name``).

  Returns:
    The robot clip (gait labels: the source's own, else vqloco.motion.labels), its report, targets, feet.
  """
  scaling = scaling or estimate_scaling([kp], retargeter.legs, retargeter.config)
  ft = compute_foot_targets(kp, retargeter.legs, scaling, retargeter.config)
  q, solve_s = solve_targets(retargeter, ft)
  feet = retargeter.feet_fn(ft.root_pos, ft.root_quat, q)
  clip = clip_lib.MotionClip(
      name=name or kp.name,
      source=kp.source,
      fps=kp.fps,
      root_pos=ft.root_pos,
      root_quat=ft.root_quat,
      joint_pos=q,
      gait=np.zeros(kp.num_frames, np.int8) if kp.gait is None else kp.gait,
      loop=kp.loop,
      robot=retargeter.robot.spec.name,
  )
  if kp.gait is None:
    clip = labels_lib.label_clip(clip)
  knees = ik_lib.knee_heights(retargeter.robot, ft.root_pos, ft.root_quat, q)
  report = compute_report(feet, q, ft, retargeter.legs, kp.fps, solve_s, retargeter.config.contact, knees)
  return RetargetResult(clip=clip, report=report, targets=ft, feet=feet)


def _unique_names(clips: Sequence[kp_lib.KeypointClip]) -> list[str]:
  names, seen = [], {}
  for c in clips:
    seen[c.name] = seen.get(c.name, 0) + 1
    names.append(c.name if seen[c.name] == 1 else f"{c.name}_{seen[c.name]}")
  return names


def _source_pieces(
    sources: Sequence[kp_lib.KeypointClip],
    formats: Sequence[str],
    drop_lying: bool | None,
    lying: kp_lib.LyingConfig,
    contact: kp_lib.ContactConfig,
) -> list[tuple[kp_lib.KeypointClip, tuple[int, int]]]:
  """The clips to retarget with their source frame ranges: sources split by keypoints.split_lying where
  lying frames are dropped (``drop_lying``; None: for dog_mocap files only), else whole."""
  pieces = []
  for kp, fmt in zip(sources, formats):
    if fmt == "dog_mocap" if drop_lying is None else drop_lying:
      pieces += kp_lib.split_lying(kp, lying, contact)
    else:
      pieces.append((kp, (0, kp.num_frames)))
  if not pieces:
    raise ValueError(
        f"retarget_files: every frame of {[kp.source for kp in sources]} is in a lying segment "
        f"({lying}); pass drop_lying=False to retarget them anyway"
    )
  return pieces


def retarget_files(
    inputs: Sequence[str | os.PathLike],
    format: str | None = None,  # noqa: A002
    config: RetargetConfig | None = None,
    robot: robot_lib.RobotModel | None = None,
    shared_scaling: bool = True,
    drop_lying: bool | None = None,
    lying: kp_lib.LyingConfig = kp_lib.LyingConfig(),
    force: bool = False,
) -> tuple[list[clip_lib.MotionClip], dict]:
  """Reads keypoint files, checks their frame rate and scale (vqloco.validate.keypoints) and retargets them.

  Args:
    inputs: keypoint files (see vqloco.motion.keypoints.read_keypoints).
    format: one of keypoints.FORMATS, or None to tell each file's format from its name.
    config: retargeting settings (default RetargetConfig()).
    robot: the target robot (default vqloco.robot.make_robot()).
    shared_scaling: estimate one Scaling from all inputs pooled (one animal; keeps speeds and heights
      consistent across clips) instead of one per clip.
    drop_lying: split each clip into its non-lying segments (rule: keypoints.LyingConfig; a lying dog
      folds its legs in ways the robot's knees cannot, which puts them 8-20 cm into the floor); pieces
      of a split clip are named ``<clip>_seg0``, ``<clip>_seg1``, ... and clips that are all lying are left
      out. None (default): on for dog_mocap files, off for keypoint .npz files.
    lying: the lying rule.
    force: accept keypoints of implausible frame rate or scale.

  Returns:
    (clips, report): report maps each clip name to its :func:`compute_report` dict plus
    ``source_frames`` [start, stop), the clip's frames in its source file.

  Raises:
    ValueError: no inputs, a bad or implausible file, or nothing left after dropping lying frames.
  """
  if not inputs:
    raise ValueError("retarget_files: no input files given")
  sources = [kp_lib.read_keypoints(p, format) for p in inputs]
  for source in sources:
    keypoint_checks.check_keypoints(source, force)
  formats = [format or kp_lib.detect_format(p) for p in inputs]
  retargeter = make_retargeter(robot, config)
  pieces = _source_pieces(sources, formats, drop_lying, lying, retargeter.config.contact)
  clips_in = [kp for kp, _ in pieces]
  shared = estimate_scaling(clips_in, retargeter.legs, retargeter.config) if shared_scaling else None
  clips, report = [], {}
  for (kp, frames), name in zip(pieces, _unique_names(clips_in)):
    result = retarget_clip(retargeter, kp, scaling=shared, name=name)
    clips.append(result.clip)
    report[name] = {**result.report, "source_frames": [int(frames[0]), int(frames[1])]}
  return clips, report


def write_report(report: dict, path: str | os.PathLike) -> Path:
  """Writes a retargeting report (clip name -> metrics) as indented JSON; returns the path."""
  path = Path(path)
  write_text_atomic(path, json.dumps(report, indent=2) + "\n")
  return path
