"""Observations of the stage-1 imitation env (paper Sec. II-B), as pure functions, and their named layout.

The sizes depend on the robot's joint count J (vqloco.robots) and the number of future targets K;
:class:`ObservationLayout` holds them and the named slices that the envs, the networks and the analysis read
(nothing else slices an observation by hand). For J = 12 and the paper's K = 4, policy observation
``obs["state"]`` [210] = proprioception sᵖ [126] ⊕ future targets sᶠ [84]:

============ ===== ===========================================================================================
slice        size  content
============ ===== ===========================================================================================
0:90         3×30  proprio states at t−2, t−1, t (oldest first), each :func:`compute_proprio_state`:
                     +0:12  joint angles q, rad (the robot spec's joint order)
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

import dataclasses

from vqloco import robot as robot_lib
from vqloco.envs import randomize
from vqloco.motion import kinematics as kin
from vqloco.motion.clip import MotionLibrary
from vqloco.motion.sampling import ReferenceState

HISTORY_STEPS = 3
FUTURE_OFFSETS_S: tuple[float, ...] = (0.03, 0.06, 0.3, 1.0)
# The fields (name, size for J joints) of one proprio state, one future target and the privileged block.
_JOINTS, _FIXED3 = (lambda j: j), (lambda j: 3)
PROPRIO_STATE_FIELDS = (("joint_pos", _JOINTS), ("joint_vel", _JOINTS), ("body_ang_vel", _FIXED3), ("gravity", _FIXED3))
FUTURE_TARGET_FIELDS = (("joint_pos", _JOINTS), ("root_offset", _FIXED3), ("root_rot6d", lambda j: 6))
PRIVILEGED_FIELDS = (("root_lin_vel", _FIXED3), ("root_height", lambda j: 1), ("phase", lambda j: 1),
                     ("domain", randomize.params_vector_size))


def _field_slices(fields, num_joints: int, start: int) -> dict[str, slice]:
  out = {}
  for name, size in fields:
    out[name] = slice(start, start + size(num_joints))
    start += size(num_joints)
  return out


def _size(fields, num_joints: int) -> int:
  return sum(size(num_joints) for _, size in fields)


@dataclasses.dataclass(frozen=True)
class ObservationLayout:
  """Sizes and named slices of the stage-1 observations (module docstring) of a robot with ``num_joints``
  joints and ``num_future`` future targets.

  ``obs["state"]`` = [proprio states t−H+1..t | previous actions t−H..t−1 | future targets 1..K];
  ``obs["privileged_state"]`` = [``obs["state"]`` | privileged block]. :meth:`proprio_field`,
  :meth:`action`, :meth:`future_field` and :meth:`privileged_field` are slices of those vectors by name.
  """

  num_joints: int
  num_future: int = len(FUTURE_OFFSETS_S)
  history: int = HISTORY_STEPS

  @property
  def proprio_state_size(self) -> int:
    """One proprio state: q, q̇ [J each], body angular velocity [3], gravity [3]."""
    return _size(PROPRIO_STATE_FIELDS, self.num_joints)

  @property
  def proprio_size(self) -> int:
    """sᵖ: ``history`` proprio states and ``history`` previous actions (126 for J = 12)."""
    return self.history * (self.proprio_state_size + self.num_joints)

  @property
  def future_target_size(self) -> int:
    """One future target: reference q [J], root offset [3], root 6-D rotation [6]."""
    return _size(FUTURE_TARGET_FIELDS, self.num_joints)

  @property
  def future_size(self) -> int:
    """sᶠ: ``num_future`` targets."""
    return self.num_future * self.future_target_size

  @property
  def policy_size(self) -> int:
    """``obs["state"]``: sᵖ ⊕ sᶠ (210 for J = 12, K = 4)."""
    return self.proprio_size + self.future_size

  @property
  def privileged_size(self) -> int:
    """The critic-only block (47 for J = 12)."""
    return _size(PRIVILEGED_FIELDS, self.num_joints)

  @property
  def critic_size(self) -> int:
    """``obs["privileged_state"]``: the policy observation ⊕ the privileged block (257 for J = 12, K = 4)."""
    return self.policy_size + self.privileged_size

  def proprio_field(self, name: str, step: int = -1) -> slice:
    """Slice of field ``name`` (``joint_pos``, ``joint_vel``, ``body_ang_vel``, ``gravity``) of the proprio
    state ``step`` (0 = oldest, -1 = the current one) in sᵖ / ``obs["state"]``."""
    step = step % self.history
    return _field_slices(PROPRIO_STATE_FIELDS, self.num_joints, step * self.proprio_state_size)[name]

  def action(self, step: int = -1) -> slice:
    """Slice of the previous action ``step`` (0 = the oldest, t−H; -1 = t−1) in sᵖ / ``obs["state"]``."""
    start = self.history * self.proprio_state_size + (step % self.history) * self.num_joints
    return slice(start, start + self.num_joints)

  def future_field(self, name: str, target: int = 0) -> slice:
    """Slice of field ``name`` (``joint_pos``, ``root_offset``, ``root_rot6d``) of future target ``target``
    (0 = the nearest) in sᶠ."""
    return _field_slices(FUTURE_TARGET_FIELDS, self.num_joints, target * self.future_target_size)[name]

  def privileged_field(self, name: str) -> slice:
    """Slice of field ``name`` (``root_lin_vel``, ``root_height``, ``phase``, ``domain``) in the privileged
    block."""
    return _field_slices(PRIVILEGED_FIELDS, self.num_joints, 0)[name]

  def slices(self) -> dict[str, slice]:
    """Every named slice of ``obs["state"]`` and ``obs["privileged_state"]`` (``state/...``, ``critic/...``),
    e.g. for documenting an exported policy's input."""
    out = {}
    for t in range(self.history):
      for name, _ in PROPRIO_STATE_FIELDS:
        out[f"state/proprio[{t}]/{name}"] = self.proprio_field(name, t)
    for t in range(self.history):
      out[f"state/action[{t}]"] = self.action(t)
    for k in range(self.num_future):
      for name, _ in FUTURE_TARGET_FIELDS:
        s = self.future_field(name, k)
        out[f"state/future[{k}]/{name}"] = slice(self.proprio_size + s.start, self.proprio_size + s.stop)
    for name, _ in PRIVILEGED_FIELDS:
      s = self.privileged_field(name)
      out[f"critic/privileged/{name}"] = slice(self.policy_size + s.start, self.policy_size + s.stop)
    return out


def compute_proprio_state(
    joint_pos: jnp.ndarray, joint_vel: jnp.ndarray, root_quat: jnp.ndarray, body_ang_vel: jnp.ndarray
) -> jnp.ndarray:
  """One proprio state [..., 2J + 6]: q [J] rad, q̇ [J] rad/s, body-frame ω [3] rad/s, body-frame gravity [3].

  Args:
    joint_pos, joint_vel: [..., J].
    root_quat: [..., 4] root orientation (w, x, y, z).
    body_ang_vel: [..., 3] root angular velocity in the body frame (MuJoCo free-joint qvel[3:6]).
  """
  return jnp.concatenate(
      [joint_pos, joint_vel, body_ang_vel, kin.gravity_in_body(root_quat)], axis=-1
  )


def proprio_from_state(robot: robot_lib.RobotModel, qpos: jnp.ndarray, qvel: jnp.ndarray) -> jnp.ndarray:
  """One proprio state [2J + 6] from MuJoCo qpos [nq] and qvel [nv] (ids from ``robot``)."""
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
  """Future-target features [..., J + 9] of references ``ref`` [...] seen from the robot's heading frame.

  Args:
    ref: reference states [...] (e.g. [K] targets ahead).
    root_pos: [3] robot root position, m (broadcast against ``ref``).
    root_quat: [4] robot root orientation.

  Returns:
    [..., J + 9]: reference joint angles [J], R_hᵀ (p_ref − p) [3], 6-D rotation of R_hᵀ R_ref [6].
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
  """[ObservationLayout.privileged_size] critic-only features: heading-frame root velocity [3] m/s, root height
  [1] m, clip phase [1], domain parameters (vqloco.envs.randomize.params_vector)."""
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
    proprio_history: [3, 2J + 6] proprio states t−2..t (t = the current state).
    action_history: [3, J] policy actions t−3..t−1.
    domain_vector: vqloco.envs.randomize.params_vector.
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
  """``{"state": policy obs, "privileged_state": critic obs}`` (:class:`ObservationLayout`).

  Args:
    proprio_history: [3, 2J + 6] proprio states t−2..t.
    action_history: [3, J] actions t−3..t−1.
    future: [K, J + 9] future targets.
    privileged: critic-only features.
  """
  policy = jnp.concatenate([proprio_history.reshape(-1), action_history.reshape(-1), future.reshape(-1)])
  return {"state": policy, "privileged_state": jnp.concatenate([policy, privileged])}
