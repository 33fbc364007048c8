"""The robot specs and their registry: every robot fact vqloco uses, in one place per robot.

A :class:`RobotSpec` names a robot's MJCF (``assets/``), its joints, actuators, feet and fall-test boxes (by
name patterns over the legs), the leg order, the joint-sign convention of its own data, its limits, PD gains
and the retargeting settings that depend on its legs. Everything downstream takes its sizes from a spec (or
the :class:`~vqloco.robot.RobotModel` built from one): joint count, observation layout
(vqloco.envs.observations), network input and output sizes, retargeting legs.

Leg order everywhere is the data's: front right, front left, hind right, hind left (:data:`LEG_SIDES`), each
leg's joints from the body outwards (abduction, hip, knee): joint index ``parts * leg + part``.

Registered robots (:func:`get_spec`; the default is the Max):

* ``max``: the paper's Tencent Max (13.0 kg), ``assets/quadruped.xml`` from the figures of ``max.urdf``.
* ``go2``: the Unitree Go2 (15.2 kg), ``assets/go2.xml``, the project's own MJCF with primitive collision geoms
  written from the kinematic and inertial figures of mujoco_menagerie's ``unitree_go2/go2_mjx.xml`` /
  ``go2.xml`` (BSD-3-Clause, copyright Unitree Robotics; see the comment at the top of the file).
"""

from __future__ import annotations

import dataclasses

import numpy as np

# The data's leg order: (front/hind, right/left) of each leg slot, for every robot.
LEG_SIDES: tuple[tuple[str, str], ...] = (("front", "right"), ("front", "left"), ("hind", "right"), ("hind", "left"))
LEG_MIRROR: tuple[int, ...] = (1, 0, 3, 2)  # the left/right counterpart of each leg slot


@dataclasses.dataclass(frozen=True)
class RobotSpec:
  """One robot (module docstring).

  Attributes:
    name: registry name (``--robot NAME``).
    mjcf: robot MJCF file in the assets folder (vqloco.paths).
    scene: flat-ground scene MJCF (robot + a geom named ``floor_geom``) in the assets folder.
    legs: leg name prefixes in the data's leg order (:data:`LEG_SIDES`).
    joint_parts: each leg's joint names from the body outwards (abduction, hip, knee).
    joint_pattern, actuator_pattern, foot_pattern, thigh_pattern, calf_pattern: MJCF names, formatted with
      ``leg`` and ``part``; the thigh and calf boxes are the fall / obstacle test geoms.
    trunk_body, trunk_geom, root_joint, floor_geom, home_key: MJCF names.
    velocity_limits: joint speed limit per joint part, rad/s.
    torque_limit: nominal torque limit of the first joint part, N m (the other parts scale it by
      ``torque_scale``).
    torque_scale: per joint part, the part's limit over ``torque_limit``.
    torque_limit_range: the randomized limit of the first part, N m (other parts scaled alike).
    kp, kd: default PD gains, N m/rad and N m s/rad.
    source_joint_sign: per joint part, q_ours = sign * q_source for the robot's own data files (the Max's
      JSON clips); None: the robot has no such data in vqloco.
    ik_knee_upper: upper knee bound of the retargeting IK, rad (keeps the home knee branch); None: the MJCF
      range.
    credit: where the robot's figures come from.
  """

  name: str
  mjcf: str
  scene: str
  legs: tuple[str, ...]
  joint_parts: tuple[str, ...]
  velocity_limits: tuple[float, ...]
  torque_limit: float
  torque_limit_range: tuple[float, float]
  kp: float
  kd: float
  torque_scale: tuple[float, ...] = (1.0, 1.0, 1.0)
  joint_pattern: str = "{leg}_{part}_joint"
  actuator_pattern: str = "{leg}_{part}"
  foot_pattern: str = "{leg}_foot"
  thigh_pattern: str = "{leg}_thigh"
  calf_pattern: str = "{leg}_calf"
  trunk_body: str = "trunk"
  trunk_geom: str = "trunk"
  root_joint: str = "root"
  floor_geom: str = "floor"
  home_key: str = "home"
  source_joint_sign: tuple[float, ...] | None = None
  ik_knee_upper: float | None = None
  credit: str = ""

  def __post_init__(self):
    parts = len(self.joint_parts)
    if len(self.legs) != len(LEG_SIDES):
      raise ValueError(f"RobotSpec {self.name}: legs must name the {len(LEG_SIDES)} leg slots {LEG_SIDES}, "
                       f"got {self.legs}")
    for field in ("velocity_limits", "torque_scale") + (("source_joint_sign",) if self.source_joint_sign else ()):
      if len(getattr(self, field)) != parts:
        raise ValueError(f"RobotSpec {self.name}.{field}: expected one value per joint part {self.joint_parts}, "
                         f"got {getattr(self, field)}")
    lo, hi = self.torque_limit_range
    if not (0 < lo <= self.torque_limit <= hi and self.kp > 0 and self.kd > 0):
      raise ValueError(f"RobotSpec {self.name}: needs 0 < torque_limit_range[0] <= torque_limit <= "
                       f"torque_limit_range[1] and kp, kd > 0")

  def _names(self, pattern: str) -> tuple[str, ...]:
    return tuple(pattern.format(leg=leg, part=part) for leg in self.legs for part in self.joint_parts)

  @property
  def joint_names(self) -> tuple[str, ...]:
    """[J] hinge joint names, leg order x joint parts."""
    return self._names(self.joint_pattern)

  @property
  def actuator_names(self) -> tuple[str, ...]:
    """[J] actuator names, as the joints."""
    return self._names(self.actuator_pattern)

  def leg_names(self, pattern: str) -> tuple[str, ...]:
    """[4] names of ``pattern`` (one per leg, formatted with ``leg``)."""
    return tuple(pattern.format(leg=leg) for leg in self.legs)

  @property
  def num_legs(self) -> int:
    return len(self.legs)

  @property
  def joints_per_leg(self) -> int:
    return len(self.joint_parts)

  @property
  def num_joints(self) -> int:
    """J, the actuated joints (and the action size)."""
    return self.num_legs * self.joints_per_leg

  def per_joint(self, per_part) -> np.ndarray:
    """[J] a per-joint-part sequence tiled over the legs."""
    return np.tile(np.asarray(per_part, np.float64), self.num_legs)

  def joint_mirror_partner(self) -> np.ndarray:
    """[J] index of each joint's left/right counterpart (same part of the mirrored leg)."""
    parts = self.joints_per_leg
    return np.array([LEG_MIRROR[j // parts] * parts + j % parts for j in range(self.num_joints)])


MAX = RobotSpec(
    name="max",
    mjcf="quadruped.xml",
    scene="scene.xml",
    legs=("FR", "FL", "HR", "HL"),
    joint_parts=("hip", "thigh", "knee"),
    calf_pattern="{leg}_calf",
    velocity_limits=(20.0, 20.0, 33.0),  # max.urdf
    torque_limit=18.0,  # max.urdf effort limit
    torque_limit_range=(16.0, 20.0),  # the paper's randomization range
    # The data's source uses Kp = 50, Kd = 0.5; with them the 13 kg robot sags 3.7 cm below its home height,
    # so vqloco uses 100 and 1.0 (1.4 cm sag, tests/test_robot.py).
    kp=100.0,
    kd=1.0,
    # max.urdf turns thigh and knee about -y, our MJCF about +y: q_ours = (1, -1, -1) q_max per leg.
    source_joint_sign=(1.0, -1.0, -1.0),
    ik_knee_upper=-0.05,
    credit="Tencent Robotics X, max.urdf (../shared/data/README.md, section 4)",
)

GO2 = RobotSpec(
    name="go2",
    mjcf="go2.xml",
    scene="go2_scene.xml",
    legs=("FR", "FL", "RR", "RL"),
    joint_parts=("hip", "thigh", "calf"),
    velocity_limits=(30.1, 30.1, 15.7),  # Unitree go2_description URDF
    torque_limit=23.7,  # mujoco_menagerie go2.xml: hip and thigh motors +-23.7 N m
    torque_scale=(1.0, 1.0, 45.43 / 23.7),  # the knee (calf) motor: +-45.43 N m
    torque_limit_range=(21.3, 26.1),  # +-10 % of nominal, as the Max's 16-20 N m about 18
    kp=100.0,
    kd=1.0,
    trunk_body="base",
    ik_knee_upper=None,  # the MJCF knee range (-2.72, -0.84) rad already keeps the home branch
    credit="mujoco_menagerie unitree_go2 (BSD-3-Clause, Unitree Robotics)",
)

REGISTRY: dict[str, RobotSpec] = {spec.name: spec for spec in (MAX, GO2)}
DEFAULT_ROBOT = MAX.name


def get_spec(name: str | RobotSpec) -> RobotSpec:
  """The registered spec called ``name`` (a spec passes through).

  Raises:
    ValueError: an unknown name (the message lists the registered robots).
  """
  if isinstance(name, RobotSpec):
    return name
  if name not in REGISTRY:
    raise ValueError(f"unknown robot {name!r}; registered robots: {sorted(REGISTRY)}")
  return REGISTRY[name]
