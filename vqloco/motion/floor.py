"""Floor repair of retargeted clips: the legs' IK re-solved where a reference foot goes below the floor.

Some retargeted clips ask for feet below the floor: the lifelike Max retargets put a foot more than 3 cm under
it in up to 9 % of their frames and as deep as 0.21 m (``dog_idle_004``; benchmarks/RESULTS.md E34), mostly
in runs of 10-30 frames during fast phases. No simulated robot can follow such a foot, and the tracker's falls
come shortly before several of those runs; the same clips also leave the MJCF joint ranges (an abduction of
1.44 rad against 0.7) in up to 7 % of their frames. :func:`repair_floor_penetration` keeps the root motion
and moves only the offending legs: each leg's joints are re-solved by the retargeting IK (vqloco.motion.ik,
its floor cost, inside the joint ranges, with a strong smoothness term) towards its own foot positions, and
blended into the clip over the frames where that leg penetrates or leaves its range, widened by ``pad_s`` and
ramped over ``ramp_s``. Frames and legs that need nothing keep their joint angles bit for bit.

Heights are of foot-sphere centres (vqloco.motion.kinematics.foot_positions); a foot is below the floor when
its centre is lower than the sphere radius minus ``tolerance``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from vqloco import robot as robot_lib
from vqloco.motion import ik as ik_lib
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import MotionClip


@dataclasses.dataclass(frozen=True)
class FloorRepairConfig:
  """Floor repair settings.

  Attributes:
    tolerance: a foot centre this far below its sphere radius still counts as on the floor, m (the lifelike
      clips stand with their feet 3-10 mm in it: a model difference, left alone).
    pad_s: each leg's repaired span reaches this far before and after its penetrating frames, s.
    ramp_s: the blend from the clip's joints to the repaired ones ramps over +-ramp_s around the padded
      span's edges, s (<= pad_s, so every penetrating frame is fully repaired).
    iterations: Gauss-Newton iterations of the IK.
    smoothness: the IK's frame-to-frame smoothness weight, per rad^2 (vqloco.motion.ik.IKWeights; the
      retargeting's 1e-4 let neighbouring frames of ``dog_idle_004`` take different knee/hip solutions,
      133 rad/s between them; 1.0 keeps the repaired legs at <= 27 rad/s where the clip reached 60).
  """

  tolerance: float = 0.02
  smoothness: float = 1.0
  pad_s: float = 0.05
  ramp_s: float = 0.04
  iterations: int = 96

  def __post_init__(self):
    for name in ("tolerance", "pad_s", "ramp_s", "smoothness"):
      if not getattr(self, name) >= 0:
        raise ValueError(f"FloorRepairConfig.{name} must be >= 0, got {getattr(self, name)!r}")
    if self.ramp_s > self.pad_s:
      raise ValueError(f"FloorRepairConfig.ramp_s ({self.ramp_s}) must be <= pad_s ({self.pad_s}): the ramp "
                       "lies inside the padded span")
    if not (isinstance(self.iterations, int) and self.iterations >= 1):
      raise ValueError(f"FloorRepairConfig.iterations must be an int >= 1, got {self.iterations!r}")


RANGE_SLACK = 1e-3  # rad: a joint this far outside its MJCF range still counts as inside


def _max_speed(clip: MotionClip) -> float:
  """The largest frame-to-frame joint speed of a clip, rad/s."""
  return float(np.abs(np.diff(clip.joint_pos, axis=0)).max() * clip.fps) if clip.num_frames > 1 else 0.0


def foot_heights(clip: MotionClip, robot: robot_lib.RobotModel, fk: kin.ForwardKinematics | None = None) -> np.ndarray:
  """[T, 4] world height of each foot-sphere centre of a clip, m."""
  fk = fk or kin.make_forward_kinematics(robot)
  feet = kin.foot_positions(fk, clip.root_pos, clip.root_quat, clip.joint_pos)
  return np.asarray(feet[..., 2], np.float64)


def _spans(mask: np.ndarray, pad: int, ramp: int) -> np.ndarray:
  """[T] blend weight in [0, 1] of one leg: ``mask`` widened by ``pad`` frames (a max filter), then smoothed by
  a box filter of half-width ``ramp`` <= ``pad`` (so masked frames stay at 1, and the weight reaches 0 at most
  ``pad + ramp`` frames from them)."""
  t = len(mask)
  if not mask.any():
    return np.zeros(t)
  wide = (np.convolve(mask.astype(float), np.ones(2 * pad + 1))[pad : pad + t] > 0).astype(float)
  if ramp == 0:
    return wide
  kernel = np.ones(2 * ramp + 1) / (2 * ramp + 1)
  padded = np.pad(wide, ramp, mode="edge")
  return np.clip(np.convolve(padded, kernel, mode="valid"), 0.0, 1.0)


def repair_floor_penetration(
    clip: MotionClip, robot: robot_lib.RobotModel | None = None, config: FloorRepairConfig = FloorRepairConfig(),
) -> tuple[MotionClip, dict[str, float]]:
  """The clip with every foot kept above the floor by re-solving the penetrating legs' IK (module docstring).

  Returns:
    (repaired clip: same name, root motion and gait labels, ``source`` marked ``+floor``; report: the lowest
    foot centre before and after (m), the fraction of frames with a foot below the floor before and after and
    with a joint outside its range before, the fraction of (frame, leg) joint triples changed, the largest
    joint change (rad) and the largest joint speed before and after (rad/s)).
  """
  robot = robot or robot_lib.make_robot(spec=clip.robot)
  fk = kin.make_forward_kinematics(robot)
  legs = ik_lib.make_robot_legs(robot, fk)
  radius = legs.foot_radius
  heights = foot_heights(clip, robot, fk)
  q = clip.joint_pos
  outside = ((q < legs.lower - RANGE_SLACK) | (q > legs.upper + RANGE_SLACK)).reshape(len(q), -1, ik_lib.JOINTS_PER_LEG).any(-1)
  below = heights < radius - config.tolerance  # [T, 4]
  report = {"lowest_before_m": float(heights.min()), "frames_below_before": float(below.any(axis=1).mean()),
            "frames_outside_range_before": float(outside.any(axis=1).mean())}
  below = below | outside  # the legs to re-solve
  if not below.any():
    report.update(lowest_after_m=report["lowest_before_m"], frames_below_after=0.0, changed_fraction=0.0,
                  max_joint_change_rad=0.0, max_joint_speed_before=_max_speed(clip),
                  max_joint_speed_after=_max_speed(clip))
    return clip, report
  solve = ik_lib.make_ik_solver(robot, ik_lib.IKWeights(smoothness=config.smoothness),
                                ik_lib.IKConfig(iterations=config.iterations), fk=fk)
  targets = np.asarray(kin.foot_positions_in_trunk(fk, clip.joint_pos), np.float64)  # [T, 4, 3]
  rot = np.asarray(kin.quat_to_matrix(clip.root_quat), np.float64)  # [T, 3, 3] trunk -> world
  up = rot[:, 2, :]  # world +z in the trunk frame (the third row of R)
  lift = clip.root_pos[:, 2] - radius
  solved = solve(targets, up=up, lift=lift, q_init=clip.joint_pos)
  pad, ramp = int(round(config.pad_s * clip.fps)), int(round(config.ramp_s * clip.fps))
  weight = np.stack([_spans(below[:, leg], pad, ramp) for leg in range(below.shape[1])], axis=1)  # [T, 4]
  per_joint = np.repeat(weight, ik_lib.JOINTS_PER_LEG, axis=1)  # [T, 12]
  joint_pos = np.where(per_joint > 0, clip.joint_pos + per_joint * (solved - clip.joint_pos), clip.joint_pos)
  out = dataclasses.replace(clip, joint_pos=joint_pos, source=f"{clip.source} +floor")
  after = foot_heights(out, robot, fk)
  report.update(
      lowest_after_m=float(after.min()),
      frames_below_after=float((after < radius - config.tolerance).any(axis=1).mean()),
      changed_fraction=float((weight > 0).mean()),
      max_joint_change_rad=float(np.abs(joint_pos - clip.joint_pos).max()),
      max_joint_speed_before=_max_speed(clip), max_joint_speed_after=_max_speed(out),
  )
  return out, report
