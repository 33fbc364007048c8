"""Observations of the stage-1 imitation env (paper Sec. II-B), as pure functions.

Policy observation ``obs["state"]`` [210] = proprioception sᵖ [126] ⊕ future targets sᶠ [84]:

============ ===== ===========================================================================================
slice        size  content
============ ===== ===========================================================================================
0:90         3×30  proprio states at t−2, t−1, t (oldest first), each :func:`compute_proprio_state`:
                     +0:12  joint angles q, rad (vqloco.robot.JOINT_NAMES order)
                     +12:24 joint velocities q̇, rad/s
                     +24:27 root angular velocity, body frame, rad/s (free-joint qvel[3:6])
                     +27:30 unit gravity direction in the body frame (0, 0, −1 when upright)
90:126       3×12  policy actions at t−3, t−2, t−1 (oldest first), as output by the policy (before
                   ``action_scale`` and latency)
126:210      4×21  reference at t + 0.03, 0.06, 0.3, 1.0 s (nearest first), each :func:`compute_future_target`:
                     +0:12  reference joint angles, rad
                     +12:15 reference root position minus the robot's, in the robot's heading frame, m
                            (x forward, y left, z = height difference)
                     +15:21 reference root orientation in the robot's heading frame, 6-D rotation: the first
                            two columns of R = R_heading(robot)ᵀ R_ref, column-major (r00, r10, r20, r01, r11,
                            r21)
============ ===== ===========================================================================================

Critic observation ``obs["privileged_state"]`` [257] = the policy observation [210] ⊕ privileged [47]:
root linear velocity in the robot's heading frame (3, m/s), root height (1, m), clip phase t / duration
(1; for looping clips the phase within the cycle), and the domain parameters (42,
vqloco.envs.randomize.params_vector). Nothing is normalised here; the learner's normaliser does that.
At reset the three proprio states are the initial state repeated and the previous actions are zeros.
"""

from __future__ import annotations

import jax.numpy as jnp

from vqloco import robot as robot_lib
from vqloco.envs import randomize
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import MotionLibrary
from vqloco.motion.sampling import ReferenceState

HISTORY_STEPS = 3
PROPRIO_STATE_SIZE = 2 * robot_lib.NUM_JOINTS + 6
PROPRIO_SIZE = HISTORY_STEPS * (PROPRIO_STATE_SIZE + robot_lib.NUM_JOINTS)
FUTURE_TARGET_SIZE = robot_lib.NUM_JOINTS + 3 + 6
FUTURE_OFFSETS_S: tuple[float, ...] = (0.03, 0.06, 0.3, 1.0)
PRIVILEGED_EXTRA_SIZE = 3 + 1 + 1 + randomize.PARAMS_VECTOR_SIZE


def policy_obs_size(num_future: int = len(FUTURE_OFFSETS_S)) -> int:
  """Size of the policy observation: 126 + 21 per future target (210 for the paper's four)."""
  return PROPRIO_SIZE + num_future * FUTURE_TARGET_SIZE


def critic_obs_size(num_future: int = len(FUTURE_OFFSETS_S)) -> int:
  """Size of the critic observation: the policy observation + 47 privileged values."""
  return policy_obs_size(num_future) + PRIVILEGED_EXTRA_SIZE


def compute_proprio_state(
    joint_pos: jnp.ndarray, joint_vel: jnp.ndarray, root_quat: jnp.ndarray, body_ang_vel: jnp.ndarray
) -> jnp.ndarray:
  """One proprio state [..., 30]: q [12] rad, q̇ [12] rad/s, body-frame ω [3] rad/s, body-frame gravity [3].

  Args:
    joint_pos, joint_vel: [..., 12].
    root_quat: [..., 4] root orientation (w, x, y, z).
    body_ang_vel: [..., 3] root angular velocity in the body frame (MuJoCo free-joint qvel[3:6]).
  """
  return jnp.concatenate(
      [joint_pos, joint_vel, body_ang_vel, kin.gravity_in_body(root_quat)], axis=-1
  )


def proprio_from_state(robot: robot_lib.RobotModel, qpos: jnp.ndarray, qvel: jnp.ndarray) -> jnp.ndarray:
  """One proprio state [30] from MuJoCo qpos [nq] and qvel [nv] (ids from ``robot``)."""
  r, v = robot.root_qpos_adr, robot.root_qvel_adr
  return compute_proprio_state(
      qpos[robot.joint_qpos_adr], qvel[robot.joint_qvel_adr], qpos[r + 3 : r + 7], qvel[v + 3 : v + 6]
  )


def clip_phase(lib: MotionLibrary, clip_id: jnp.ndarray, clip_time: jnp.ndarray) -> jnp.ndarray:
  """[] clip phase in [0, 1]: t / duration, within the current cycle for looping clips."""
  duration = lib.duration[clip_id]
  return jnp.where(
      lib.loop[clip_id], jnp.mod(clip_time, duration) / duration, jnp.clip(clip_time / duration, 0.0, 1.0)
  )


def push_history(history: jnp.ndarray, latest: jnp.ndarray) -> jnp.ndarray:
  """Drops the oldest row of ``history`` [H, n] and appends ``latest`` [n] (oldest first)."""
  return jnp.concatenate([history[1:], latest[None]], axis=0)


def rotation_6d(quat: jnp.ndarray) -> jnp.ndarray:
  """[..., 6] first two columns of the rotation matrix of [..., 4] quaternions, column-major."""
  m = kin.quat_to_matrix(quat)
  return jnp.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def compute_future_target(
    ref: ReferenceState, root_pos: jnp.ndarray, root_quat: jnp.ndarray
) -> jnp.ndarray:
  """Future-target features [..., 21] of references ``ref`` [...] seen from the robot's heading frame.

  Args:
    ref: reference states [...] (e.g. [K] targets ahead).
    root_pos: [3] robot root position, m (broadcast against ``ref``).
    root_quat: [4] robot root orientation.

  Returns:
    [..., 21]: reference joint angles [12], R_hᵀ (p_ref − p) [3], 6-D rotation of R_hᵀ R_ref [6].
  """
  heading = kin.heading_quat(root_quat)
  shape = ref.root_pos.shape[:-1]
  heading_b = jnp.broadcast_to(heading, shape + (4,))
  offset = kin.quat_rotate_inverse(heading_b, ref.root_pos - root_pos)
  relative = kin.quat_multiply(kin.quat_conjugate(heading_b), ref.root_quat)
  return jnp.concatenate([ref.joint_pos, offset, rotation_6d(relative)], axis=-1)


def compute_privileged(
    root_pos: jnp.ndarray,
    root_quat: jnp.ndarray,
    root_lin_vel: jnp.ndarray,
    phase: jnp.ndarray,
    domain_vector: jnp.ndarray,
) -> jnp.ndarray:
  """[47] critic-only features: heading-frame root velocity [3] m/s, root height [1] m, clip phase [1],
  domain parameters [42]."""
  return jnp.concatenate([
      kin.vector_to_heading_frame(root_lin_vel, root_quat),
      root_pos[2:3],
      jnp.reshape(phase, (1,)),
      domain_vector,
  ])


def compute_observation(
    robot: robot_lib.RobotModel,
    qpos: jnp.ndarray,
    qvel: jnp.ndarray,
    future: ReferenceState,
    phase: jnp.ndarray,
    proprio_history: jnp.ndarray,
    action_history: jnp.ndarray,
    domain_vector: jnp.ndarray,
) -> dict[str, jnp.ndarray]:
  """The policy and critic observations of one env (layout in the module docstring).

  Args:
    robot: qpos/qvel addresses.
    qpos, qvel: [nq], [nv] current MuJoCo state.
    future: [K] reference states at the future offsets.
    phase: [] clip phase (:func:`clip_phase`).
    proprio_history: [3, 30] proprio states t−2..t (t = the current state).
    action_history: [3, 12] policy actions t−3..t−1.
    domain_vector: [42] vqloco.envs.randomize.params_vector.
  """
  r, v = robot.root_qpos_adr, robot.root_qvel_adr
  root_pos, root_quat = qpos[r : r + 3], qpos[r + 3 : r + 7]
  targets = compute_future_target(future, root_pos, root_quat)
  privileged = compute_privileged(root_pos, root_quat, qvel[v : v + 3], phase, domain_vector)
  return assemble_observation(proprio_history, action_history, targets, privileged)


def assemble_observation(
    proprio_history: jnp.ndarray,
    action_history: jnp.ndarray,
    future: jnp.ndarray,
    privileged: jnp.ndarray,
) -> dict[str, jnp.ndarray]:
  """``{"state": policy obs [210], "privileged_state": critic obs [257]}`` (layout in the module docstring).

  Args:
    proprio_history: [3, 30] proprio states t−2..t.
    action_history: [3, 12] actions t−3..t−1.
    future: [K, 21] future targets.
    privileged: [47] critic-only features.
  """
  policy = jnp.concatenate([proprio_history.reshape(-1), action_history.reshape(-1), future.reshape(-1)])
  return {"state": policy, "privileged_state": jnp.concatenate([policy, privileged])}
