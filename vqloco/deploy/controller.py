"""The control loop of a robot program around an exported policy, for a batch of B robots (NumPy).

Each control step: the measurement becomes a proprio state (pushed into the history after the first step),
the task part (stage 1: the reference's future targets; stage 2: the command context) completes the input,
the policy gives an action and its code, and the action becomes PD targets from the measured q, q̇. The PD
law itself runs at the motor rate outside (policy.json ``pd``): vqloco.sim2sim in native MuJoCo, vqloco.play.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from vqloco.deploy import observe
from vqloco.deploy.bundle import ExportedPolicy
from vqloco.deploy.reference import ClipReference


class Measurement(NamedTuple):
  """What the robot measures at a control step, [B, ...] each.

  Attributes:
    q, qd: [B, 12] joint angles rad and velocities rad/s (policy.json joint order).
    root_pos: [B, 3] root position, world frame, m (stage 1 and the stage-2 height).
    root_quat: [B, 4] root orientation (w, x, y, z), world frame.
    body_ang_vel: [B, 3] root angular velocity, body frame, rad/s.
    lin_vel: [B, 3] root linear velocity, world frame, m/s (stage 2).
  """

  q: np.ndarray
  qd: np.ndarray
  root_pos: np.ndarray
  root_quat: np.ndarray
  body_ang_vel: np.ndarray
  lin_vel: np.ndarray


class Decision(NamedTuple):
  """One control step's output, [B, ...]: the policy input and output and the PD targets to hold."""

  obs: np.ndarray
  action: np.ndarray
  code: np.ndarray
  q_target: np.ndarray
  qd_target: np.ndarray


def clip_task(clips: list[ClipReference], step: int, m: Measurement) -> np.ndarray:
  """[B, K·21] stage-1 task input: robot b tracks ``clips[b]`` at control step ``step``."""
  joint, pos, quat = (np.stack(x) for x in zip(*(c.future(step) for c in clips)))
  return observe.future_targets(joint, pos, quat, m.root_pos, m.root_quat)


def command_task(command: np.ndarray, m: Measurement) -> np.ndarray:
  """[B, 6] stage-2 task input of commands [B, 3] (direction rad world frame, speed m/s, height m)."""
  command = np.asarray(command)
  return observe.compute_context(m.root_quat, m.lin_vel, m.root_pos[:, 2], command[:, 0], command[:, 1],
                                 command[:, 2])


@dataclasses.dataclass(eq=False)
class Controller:
  """The policy's control loop for B robots (module docstring); call :meth:`reset` then :meth:`step`.

  Attributes:
    exported: the loaded export.
    batch: B.
  """

  exported: ExportedPolicy
  batch: int

  def __post_init__(self):
    self.history = observe.ObservationHistory(self.batch)
    self._last_action: np.ndarray | None = None

  def reset(self, m: Measurement) -> None:
    """Starts an episode from the measurement ``m``."""
    self.history.reset(self._state(m))
    self._last_action = None

  def _state(self, m: Measurement) -> np.ndarray:
    return observe.proprio_state(m.q, m.qd, m.root_quat, m.body_ang_vel).astype(np.float32)

  def step(self, m: Measurement, task: np.ndarray) -> Decision:
    """One control step from the measurement ``m`` and the task input ``task`` [B, F]."""
    if self._last_action is not None:
      self.history.push(self._state(m), self._last_action)
    obs = self.history.observation(task)
    action, code = self.exported.policy(obs)
    spec = self.exported.spec
    q_target, qd_target = observe.compute_pd_targets(spec.action, action, m.q, m.qd, spec.control_dt)
    self._last_action = np.asarray(action, np.float32)
    return Decision(obs, action, code, q_target, qd_target)
