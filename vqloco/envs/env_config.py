"""The settings every vqloco env shares: actuation (action space, scale, home-pose prior, PD), the episode
step limit and domain randomization. The stage-1 and stage-2 env configs extend :class:`RobotEnvConfig`."""

from __future__ import annotations

import dataclasses

from vqloco import robot as robot_lib
from vqloco.envs import randomize


@dataclasses.dataclass(frozen=True)
class RobotEnvConfig:
  """Actuation, episode length and randomization of an env.

  Attributes:
    action_space: vqloco.robot.ActionSpace (the paper's Δq̇ by default).
    action_scale: the policy action is multiplied by this before the PD targets are formed.
    action_prior_gain: κ of the home-pose prior (vqloco.robot; 0 = the paper's action spaces): the scaled
      action is a residual over κ times the action that holds the home pose.
    pd: PD gains and the control step.
    max_episode_steps: episode step limit (a truncation), control steps.
    randomization: domain randomization ranges (vqloco.envs.randomize).
  """

  action_space: robot_lib.ActionSpace | str = robot_lib.ActionSpace.DELTA_QDOT
  action_scale: float = 1.0
  action_prior_gain: float = 0.0
  pd: robot_lib.PDConfig = dataclasses.field(default_factory=robot_lib.PDConfig)
  max_episode_steps: int = 300
  randomization: randomize.RandomizationConfig = dataclasses.field(
      default_factory=randomize.RandomizationConfig
  )

  def __post_init__(self):
    object.__setattr__(self, "action_space", robot_lib.ActionSpace(self.action_space))
    if self.max_episode_steps < 1:
      raise ValueError(
          f"{type(self).__name__}.max_episode_steps must be >= 1, got {self.max_episode_steps}"
      )

  def without_randomization(self):
    """A copy with every domain randomization off (evaluation), same type."""
    return dataclasses.replace(self, randomization=self.randomization.disabled())
