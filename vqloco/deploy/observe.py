"""Policy inputs from robot measurements, and PD targets from policy outputs, in NumPy (batched [B]).

The layout is vqloco.deploy.layout's. A control step of a robot program::

    history.push(proprio_state(q, qd, root_quat, body_ang_vel), previous action)   # not on the first step
    obs = history.observation(task)       # task: future_targets(...) (stage 1) or compute_context(...) (stage 2)
    action, code = policy(obs)
    q_target, qd_target = compute_pd_targets(spec.action, action, q, qd, spec.control_dt)

The PD law (policy.json ``pd``) then runs at the motor rate with the targets held.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from vqloco.deploy import frames, layout


def proprio_state(q: np.ndarray, qd: np.ndarray, root_quat: np.ndarray, body_ang_vel: np.ndarray) -> np.ndarray:
  """[..., 30] one proprio state: q [12] rad, q̇ [12] rad/s, body-frame ω [3] rad/s, body-frame gravity [3].

  Args:
    q, qd: [..., 12] joint angles and velocities (policy.json joint order).
    root_quat: [..., 4] root orientation (w, x, y, z) in the world frame.
    body_ang_vel: [..., 3] root angular velocity in the body frame, rad/s.
  """
  return np.concatenate([q, qd, body_ang_vel, frames.gravity_in_body(root_quat)], axis=-1)


def future_targets(
    ref_joint_pos: np.ndarray,
    ref_root_pos: np.ndarray,
    ref_root_quat: np.ndarray,
    root_pos: np.ndarray,
    root_quat: np.ndarray,
) -> np.ndarray:
  """[..., K·21] the stage-1 reference targets seen from the robot's heading frame.

  Args:
    ref_joint_pos: [..., K, 12] reference joint angles at the future offsets, rad.
    ref_root_pos: [..., K, 3] reference root positions, world frame, m.
    ref_root_quat: [..., K, 4] reference root orientations, world frame.
    root_pos: [..., 3] the robot's root position, world frame, m.
    root_quat: [..., 4] the robot's root orientation.
  """
  heading = np.broadcast_to(frames.heading_quat(root_quat)[..., None, :], ref_root_quat.shape)
  offset = frames.quat_rotate_inverse(heading, ref_root_pos - root_pos[..., None, :])
  relative = frames.quat_multiply(frames.quat_conjugate(heading), ref_root_quat)
  targets = np.concatenate([ref_joint_pos, offset, frames.rotation_6d(relative)], axis=-1)
  return targets.reshape(targets.shape[:-2] + (-1,))


def compute_context(
    root_quat: np.ndarray,
    root_lin_vel: np.ndarray,
    root_height: np.ndarray,
    target_direction: np.ndarray,
    target_speed: np.ndarray,
    target_height: np.ndarray,
) -> np.ndarray:
  """[..., 6] the stage-2 context sᶜ (vqloco.deploy.layout.CONTEXT_FIELDS).

  Args:
    root_quat: [..., 4] root orientation.
    root_lin_vel: [..., 3] root linear velocity, world frame, m/s.
    root_height: [...] root height, m.
    target_direction: [...] θᵈ, world frame, rad.
    target_speed: [...] vᵈ, m/s.
    target_height: [...] hᵈ, m.
  """
  velocity = frames.vector_to_heading_frame(root_lin_vel, root_quat)[..., :2]
  relative = np.asarray(target_direction) - frames.yaw_of_quat(root_quat)
  target_velocity = np.asarray(target_speed)[..., None] * np.stack([np.cos(relative), np.sin(relative)], -1)
  return np.concatenate([velocity, np.asarray(root_height)[..., None], target_velocity,
                         np.asarray(target_height)[..., None]], axis=-1)


def compute_pd_targets(
    action_spec: Mapping[str, Any], action: np.ndarray, q: np.ndarray, qd: np.ndarray, control_dt: float
) -> tuple[np.ndarray, np.ndarray]:
  """(q_target, qd_target) [..., 12] of a policy ``action`` [..., 12] at measured q, q̇ (policy.json
  ``action.pd_targets``; vqloco.robot.compute_pd_targets with the scale and home-pose prior applied)."""
  space, scale, gain = action_spec["space"], float(action_spec["scale"]), float(action_spec["prior_gain"])
  home = np.asarray(action_spec["home_joint_angles"], dtype=np.asarray(q).dtype)
  a = scale * np.asarray(action)
  if space == "delta_qdot":
    qd_target = qd + a + gain * ((home - q) / control_dt - qd)
    return q + qd_target * control_dt, qd_target
  if space == "delta_q":
    return q + a + gain * (home - q), np.zeros_like(qd)
  if space == "absolute":
    return a + gain * np.broadcast_to(home, a.shape), np.zeros_like(qd)
  raise ValueError(f"unknown action space {space!r}")


class ObservationHistory:
  """The three latest proprio states and the three previous actions of a batch of B robots.

  After :meth:`reset` the states are the initial one repeated and the actions zeros, as in training.
  """

  def __init__(self, batch: int):
    self.proprio = np.zeros((batch, layout.HISTORY_STEPS, layout.PROPRIO_STATE_SIZE), np.float32)
    self.actions = np.zeros((batch, layout.HISTORY_STEPS, layout.NUM_JOINTS), np.float32)

  def reset(self, state: np.ndarray) -> None:
    """Starts an episode at proprio state [B, 30]."""
    self.proprio[:] = np.asarray(state, np.float32)[:, None, :]
    self.actions[:] = 0.0

  def push(self, state: np.ndarray, action: np.ndarray) -> None:
    """Appends the new proprio state [B, 30] and the action [B, 12] that led to it (oldest dropped)."""
    self.proprio[:, :-1] = self.proprio[:, 1:]
    self.proprio[:, -1] = state
    self.actions[:, :-1] = self.actions[:, 1:]
    self.actions[:, -1] = action

  def observation(self, task: np.ndarray) -> np.ndarray:
    """[B, 126 + F] policy input: the history ⊕ the task part ``task`` [B, F]."""
    b = self.proprio.shape[0]
    return np.concatenate([self.proprio.reshape(b, -1), self.actions.reshape(b, -1),
                           np.asarray(task, np.float32).reshape(b, -1)], axis=-1)
