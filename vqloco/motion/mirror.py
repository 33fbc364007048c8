"""Left-right mirroring of robot motion clips (reflection through the world x-z plane).

The mirror image of a motion: positions (x, y, z) -> (x, -y, z); orientations R -> M R M with
M = diag(1, -1, 1), i.e. quaternions (w, x, y, z) -> (w, -x, y, -z); every left leg takes its right
partner's angles and vice versa. A hinge angle keeps its sign when the reflected axis (an axial vector:
-M a) equals the partner's axis and flips it when it is the opposite: for our MJCF the hips (about +x)
flip and the thighs and knees (about +y) keep theirs. The signs come from the MJCF's joint axes.

Mirroring twice gives back the clip exactly (names and sources included).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import mujoco
import numpy as np

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.motion import clip as clip_lib

MIRROR_SUFFIX = "_mirror"
_REFLECT = np.array([1.0, -1.0, 1.0])


@dataclasses.dataclass(frozen=True)
class JointMirror:
  """How joint vectors mirror: q_mirrored = sign * q[partner].

  Attributes:
    partner: [J] index of the left/right counterpart of each joint (the robot spec's joint order).
    sign: [J] +1 or -1.
  """

  partner: np.ndarray
  sign: np.ndarray


def make_joint_mirror(robot: robot_lib.RobotModel) -> JointMirror:
  """Reads each joint's counterpart (the same joint of the mirrored leg, vqloco.robots.LEG_MIRROR) and mirror
  sign (from the MJCF axes).

  Raises:
    ValueError: when a joint's reflected axis is neither its partner's axis nor its negative.
  """
  partner = robot.spec.joint_mirror_partner()
  axes = _joint_axes_in_trunk(robot)
  reflected = -_REFLECT * axes  # an axial vector under the reflection M (det M = -1)
  sign = np.sum(reflected * axes[partner], axis=1)
  if not np.allclose(np.abs(sign), 1.0, atol=1e-6):
    raise ValueError(f"MJCF joint axes are not left-right symmetric: mirrored dot products {sign}")
  return JointMirror(partner=partner, sign=np.round(sign))


def _joint_axes_in_trunk(robot: robot_lib.RobotModel) -> np.ndarray:
  """[J, 3] hinge axes in the trunk frame at zero joint angles (MuJoCo C kinematics)."""
  model = robot.model
  data = mujoco.MjData(model)
  data.qpos[:] = 0.0
  data.qpos[robot.root_qpos_adr + 3] = 1.0  # identity root orientation
  mujoco.mj_kinematics(model, data)
  ids = [model.joint(n).id for n in robot.joint_names]
  return data.xaxis[ids].copy()


def mirror_positions(pos: np.ndarray) -> np.ndarray:
  """[..., 3] world positions reflected through the x-z plane: (x, -y, z)."""
  return np.asarray(pos) * _REFLECT


def mirror_quats(quat: np.ndarray) -> np.ndarray:
  """[..., 4] (w, x, y, z) orientations mirrored: (w, -x, y, -z) (yaw and roll flip, pitch stays)."""
  return np.asarray(quat) * np.array([1.0, -1.0, 1.0, -1.0])


def mirror_joint_pos(joint_pos: np.ndarray, mirror: JointMirror) -> np.ndarray:
  """[..., J] joint angles of the mirrored pose, rad."""
  return np.asarray(joint_pos)[..., mirror.partner] * mirror.sign


def mirror_feet(feet: np.ndarray) -> np.ndarray:
  """[..., 4, 3] per-leg points (the data's leg order) of the mirrored motion: legs swapped, y negated."""
  return mirror_positions(np.asarray(feet)[..., list(robots.LEG_MIRROR), :])


def _toggle(text: str, suffix: str) -> str:
  return text[: -len(suffix)] if text.endswith(suffix) else text + suffix


def mirror_clip(clip: clip_lib.MotionClip, mirror: JointMirror) -> clip_lib.MotionClip:
  """The left-right mirror image of ``clip``; its name and source gain (or, mirrored back, lose) the
  ``_mirror`` suffix. Gait labels, fps and looping are unchanged."""
  return clip_lib.MotionClip(
      name=_toggle(clip.name, MIRROR_SUFFIX),
      source=_toggle(clip.source, " (mirrored)"),
      fps=clip.fps,
      root_pos=mirror_positions(clip.root_pos),
      root_quat=mirror_quats(clip.root_quat),
      joint_pos=mirror_joint_pos(clip.joint_pos, mirror),
      gait=clip.gait.copy(),
      loop=clip.loop,
      robot=clip.robot,
  )


def with_mirrors(
    clips: Sequence[clip_lib.MotionClip], robot: robot_lib.RobotModel | None = None
) -> list[clip_lib.MotionClip]:
  """``clips`` followed by their mirror images (doubles a library)."""
  mirror = make_joint_mirror(robot or robot_lib.make_robot())
  clips = list(clips)
  return clips + [mirror_clip(c, mirror) for c in clips]
