"""The settings every vqloco env shares: the robot, its actuation (action space, scale, home-pose prior, PD),
the episode step limit and domain randomization. The stage-1 and stage-2 env configs extend
:class:`RobotEnvConfig`; this is the one place that holds the action space."""

from __future__ import annotations

import dataclasses

from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.configs import engine
from vqloco.envs import randomize


@dataclasses.dataclass(frozen=True)
class RobotEnvConfig:
  """The robot, its actuation, episode length and randomization of an env.

  Attributes:
    action_space: vqloco.robot.ActionSpace (the paper's Δq̇ by default).
    action_scale: the policy action is multiplied by this before the PD targets are formed.
    action_prior_gain: κ of the home-pose prior (vqloco.robot; 0 = the paper's action spaces): the scaled
      action is a residual over κ times the action that holds the home pose.
    pd: PD gains and the control step.
    max_episode_steps: episode step limit (a truncation), control steps.
    randomization: domain randomization ranges (vqloco.envs.randomize).
    robot: the registered robot (vqloco.robots; the Max by default). Its PD gains and torque limits are the
      ``pd`` and ``randomization.torque_limit_range`` defaults only for the default robot: build another
      robot's config with :func:`for_robot`.
  """

  action_space: robot_lib.ActionSpace | str = robot_lib.ActionSpace.DELTA_QDOT
  action_scale: float = 1.0
  action_prior_gain: float = 0.0
  pd: robot_lib.PDConfig = dataclasses.field(default_factory=robot_lib.PDConfig)
  max_episode_steps: int = 300
  randomization: randomize.RandomizationConfig = dataclasses.field(
      default_factory=randomize.RandomizationConfig
  )
  robot: str = robots.DEFAULT_ROBOT

  def __post_init__(self):
    spaces = tuple(s.value for s in robot_lib.ActionSpace)
    space = getattr(self.action_space, "value", self.action_space)
    engine.require(space in spaces, "env.action_space", f"one of {spaces}", space)
    object.__setattr__(self, "action_space", robot_lib.ActionSpace(space))
    if self.robot not in robots.REGISTRY:
      raise ValueError(f"{type(self).__name__}.robot must be one of {sorted(robots.REGISTRY)}, got {self.robot!r}")
    if self.max_episode_steps < 1:
      raise ValueError(
          f"{type(self).__name__}.max_episode_steps must be >= 1, got {self.max_episode_steps}"
      )

  def without_randomization(self):
    """A copy with every domain randomization off (evaluation), same type."""
    return dataclasses.replace(self, randomization=self.randomization.disabled())


def for_robot(config: RobotEnvConfig, robot: str | robots.RobotSpec):
  """``config`` for ``robot``: its name, its PD gains and nominal torque limit (the control step kept) and its
  randomized torque-limit range; everything else unchanged (same type)."""
  spec = robots.get_spec(robot)
  pd = dataclasses.replace(config.pd, kp=spec.kp, kd=spec.kd, torque_limit=spec.torque_limit)
  randomization = dataclasses.replace(config.randomization, torque_limit_range=spec.torque_limit_range)
  return dataclasses.replace(config, robot=spec.name, pd=pd, randomization=randomization)
