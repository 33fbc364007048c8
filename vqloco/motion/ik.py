"""Batched inverse kinematics of the robot's legs: leg geometry from the MJCF, per-leg FK and Jacobians, and
a projected damped Gauss-Newton solver over all frames of a clip at once.

* :func:`make_robot_legs` reads hip positions, standing foot offsets, foot radius and joint ranges from the
  MJCF by MuJoCo C kinematics of the home pose (no hard-coded lengths).
* :func:`leg_fk_and_jacobian` is the FK of the four leg chains in the trunk frame (:class:`LegChains`,
  stacked from :class:`~vqloco.motion.kinematics.ForwardKinematics`): each foot depends on its own leg's
  three joints only, so a frame's Gauss-Newton step is four 3x3 solves.
* :func:`make_ik_solver` minimises the named :class:`IKWeights` costs (foot position, joint-limit margin,
  frame-to-frame smoothness as a Jacobi sweep, closeness to the home pose, feet below the floor) inside
  the MJCF joint ranges, ``IKConfig.chunk_frames`` frames per jitted program.
* :func:`knee_heights` and :func:`make_feet_fn` are the world-frame FK checks of a solved clip (knee hinges
  by MuJoCo C, foot centres by the jitted :func:`~vqloco.motion.kinematics.foot_positions`).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vqloco import robot as robot_lib
from vqloco.motion import kinematics as kin

JOINTS_PER_LEG = 3  # the solver's leg: abduction, hip and knee hinges (one 3x3 Gauss-Newton solve per leg)

# ------------------------------------------------------------------------------------------- configs

@dataclasses.dataclass(frozen=True)
class IKWeights:
  """Weights of the IK least-squares costs (each cost is 0.5 * weight * residual^2, summed).

  Attributes:
    foot: per m^2 of foot-centre position error (all four feet).
    joint_limit: per rad^2 of a joint beyond its range shrunk by ``IKConfig.limit_margin``.
    smoothness: per rad^2 of joint change between consecutive frames.
    default_pose: per rad^2 away from the home pose (picks a natural solution when feet leave reach).
    ground: per m^2 of a foot sphere below the floor, for feet below it or that the step would take
      there (wins over the foot cost when a target is out of reach: such feet slide along the floor).
  """

  foot: float = 1.0
  joint_limit: float = 1.0
  smoothness: float = 1e-4
  default_pose: float = 1e-5
  ground: float = 1000.0


@dataclasses.dataclass(frozen=True)
class IKConfig:
  """IK solver settings.

  Attributes:
    iterations: Gauss-Newton iterations (all frames in parallel).
    damping: Levenberg-Marquardt damping added to the normal matrix.
    max_step: largest joint change per iteration, rad (a leg's step is scaled down, keeping its direction).
    limit_margin: soft joint-limit margin inside the MJCF range, rad.
    knee_upper: upper knee bound for the solver, rad (keeps the home branch, knee bent backwards); None uses
      the robot spec's ``ik_knee_upper`` (vqloco.robots; None there: the MJCF range).
    chunk_frames: frames per jitted solve (longer clips are solved chunk by chunk; one compile).
  """

  iterations: int = 24
  damping: float = 1e-6
  max_step: float = 0.3
  limit_margin: float = 0.02
  knee_upper: float | None = None
  chunk_frames: int = 1024


# ------------------------------------------------------------------------------------------- robot side


class RobotLegs(NamedTuple):
  """Leg geometry read from the MJCF through FK (trunk frame, home pose).

  hips [4, 3] leg-root body origins, m; neutral_feet [4, 3] home foot centre minus hip, m; foot_radius m;
  hip_height: hip height above the floor at home, m; hip_span: front-to-hind hip distance, m;
  home_q [12] rad; lower, upper [12] MJCF joint range, rad.
  """

  hips: np.ndarray
  neutral_feet: np.ndarray
  foot_radius: float
  hip_height: float
  hip_span: float
  home_q: np.ndarray
  lower: np.ndarray
  upper: np.ndarray


def leg_chain_bodies(fk: kin.ForwardKinematics) -> np.ndarray:
  """[4, 3] local FK body indices of each leg's chain below the trunk (abduction, hip, knee bodies).

  Raises:
    ValueError: when a leg is not 3 hinged bodies driven by joints 3 leg .. 3 leg + 2 (the IK relies on
      each foot depending on its own leg's joints only).
  """
  chains, n = [], JOINTS_PER_LEG
  for leg, body in enumerate(fk.foot_bodies):
    chain = [body]
    while fk.parents[chain[-1]] != 0:
      chain.append(fk.parents[chain[-1]])
    chain = chain[::-1]
    if [fk.joint_index[b] for b in chain] != list(range(n * leg, n * leg + n)):
      raise ValueError(f"MJCF leg {leg} ({fk.body_names[chain[0]]}): IK needs {n} hinged bodies driven by "
                       f"joints {n * leg}..{n * leg + n - 1}")
    chains.append(chain)
  return np.array(chains)


def make_robot_legs(robot: robot_lib.RobotModel, fk: kin.ForwardKinematics) -> RobotLegs:
  """Reads hip positions, standing foot offsets and foot radius from the MJCF (no hard-coded lengths),
  by MuJoCo C kinematics of the home pose with the trunk at the origin."""
  model, data = robot.model, mujoco.MjData(robot.model)
  data.qpos[:] = robot.home_qpos
  data.qpos[robot.root_qpos_adr : robot.root_qpos_adr + 7] = [0, 0, 0, 1, 0, 0, 0]  # trunk frame = world
  mujoco.mj_kinematics(model, data)
  hips = data.xpos[np.array(fk.body_ids)[leg_chain_bodies(fk)[:, 0]]].copy()
  feet = data.geom_xpos[robot.foot_geom_ids].copy()
  radius = robot.model.geom_size[robot.foot_geom_ids, 0]
  return RobotLegs(
      hips=hips,
      neutral_feet=feet - hips,
      foot_radius=float(radius.mean()),
      hip_height=float(robot.home_height + hips[:, 2].mean()),
      hip_span=float(np.linalg.norm(hips[:2].mean(0) - hips[2:].mean(0))),
      home_q=np.asarray(robot.home_joint_angles, np.float64),
      lower=robot.joint_range[:, 0].copy(),
      upper=robot.joint_range[:, 1].copy(),
  )


# ------------------------------------------------------------------------------------------- IK


class LegChains(NamedTuple):
  """The four leg chains of the FK tree stacked for vectorised IK (trunk frame; legs FR, FL, HR, HL).

  body_pos [4, 3, 3] and body_rot [4, 3, 3, 3] place each of a leg's three bodies in its parent;
  axis [4, 3, 3] and anchor [4, 3, 3] are its hinges in body frames; foot [4, 3] the foot centre in the
  last body, m.
  """

  body_pos: jnp.ndarray
  body_rot: jnp.ndarray
  axis: jnp.ndarray
  anchor: jnp.ndarray
  foot: jnp.ndarray


def make_leg_chains(fk: kin.ForwardKinematics) -> LegChains:
  """Stacks the legs of ``fk`` for :func:`leg_fk_and_jacobian` (see :func:`leg_chain_bodies`)."""
  idx = leg_chain_bodies(fk)
  return LegChains(
      body_pos=fk.body_pos[idx],
      body_rot=kin.quat_to_matrix(fk.body_quat[idx]),
      axis=fk.joint_axis[idx],
      anchor=fk.joint_anchor[idx],
      foot=fk.foot_offsets,
  )


def _axis_angle_matrix(axis: jnp.ndarray, angle: jnp.ndarray) -> jnp.ndarray:
  """Rodrigues: [..., 3] unit axes and [...] angles (rad) to [..., 3, 3] rotation matrices."""
  k = jnp.stack(
      [
          jnp.stack([jnp.zeros_like(axis[..., 0]), -axis[..., 2], axis[..., 1]], -1),
          jnp.stack([axis[..., 2], jnp.zeros_like(axis[..., 0]), -axis[..., 0]], -1),
          jnp.stack([-axis[..., 1], axis[..., 0], jnp.zeros_like(axis[..., 0])], -1),
      ],
      -2,
  )
  s, c = jnp.sin(angle)[..., None, None], jnp.cos(angle)[..., None, None]
  return jnp.eye(3) + s * k + (1 - c) * (k @ k)


def leg_fk_and_jacobian(chains: LegChains, q: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
  """Foot centres and their joint Jacobians in the trunk frame.

  Args:
    chains: stacked leg chains.
    q: [..., J] joint angles, rad (J = 4 legs x 3).

  Returns:
    (feet [..., 4, 3] m, jac [..., 4, 3 xyz, 3 joints] m/rad): column j is axis_j x (foot - anchor_j).
  """
  ql = q.reshape(q.shape[:-1] + chains.axis.shape[:2])  # [..., legs, joints per leg]
  rot = jnp.broadcast_to(jnp.eye(3), ql.shape[:-1] + (3, 3))
  pos = jnp.zeros(ql.shape[:-1] + (3,))
  anchors, axes = [], []
  for k in range(JOINTS_PER_LEG):
    pos = pos + jnp.einsum("...ij,...j->...i", rot, chains.body_pos[:, k])
    rot = rot @ chains.body_rot[:, k]
    anchor = pos + jnp.einsum("...ij,...j->...i", rot, chains.anchor[:, k])
    axes.append(jnp.einsum("...ij,...j->...i", rot, chains.axis[:, k]))
    rot = rot @ _axis_angle_matrix(chains.axis[:, k], ql[..., k])
    pos = anchor - jnp.einsum("...ij,...j->...i", rot, chains.anchor[:, k])
    anchors.append(anchor)
  feet = pos + jnp.einsum("...ij,...j->...i", rot, chains.foot)
  jac = jnp.stack([jnp.cross(a, feet - p) for a, p in zip(axes, anchors)], axis=-1)
  return feet, jac


def _solve3(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """Solves [..., 3, 3] a x = [..., 3] b by the adjugate (cheap and vectorised; a is SPD here)."""
  r0, r1, r2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
  c0, c1, c2 = jnp.cross(r1, r2), jnp.cross(r2, r0), jnp.cross(r0, r1)
  det = jnp.sum(r0 * c0, axis=-1, keepdims=True)
  return (c0 * b[..., :1] + c1 * b[..., 1:2] + c2 * b[..., 2:]) / det


class IKFrames(NamedTuple):
  """Per-frame IK inputs, trunk frame ([N, ...]).

  targets [N, 4, 3] foot-centre targets, m; foot_w [N, 4] foot cost scale; up [N, 3] world +z in the
  trunk frame and lift [N] root height minus foot radius, m (a foot at p clears the floor by
  up . p + lift); link [N, 1, 1] 1 where frame t is joined to t + 1 by the smoothness cost.
  """

  targets: jnp.ndarray
  foot_w: jnp.ndarray
  up: jnp.ndarray
  lift: jnp.ndarray
  link: jnp.ndarray


def _gauss_newton_step(chains, weights, cfg, bounds, q, frames: IKFrames):
  """One projected damped Gauss-Newton step of all frames at once; q [N, 12] rad -> [N, 12] rad.

  Floor: a leg whose foot is below the floor, or whose unconstrained step would take it there, gets the
  linearised floor residual (clearance after the step) in its least squares, so feet pulled by an
  unreachable target slide along the floor instead of through it. Joint bounds: joints at a bound that
  the step pushes outwards are frozen and the other joints re-solved (projected Newton).
  """
  lower, upper, soft_lo, soft_hi, home = bounds
  feet, jac = leg_fk_and_jacobian(chains, q)
  ql = q.reshape((-1,) + chains.axis.shape[:2])
  q_prev = jnp.concatenate([ql[:1], ql[:-1]])  # Jacobi sweep: neighbours from the last iterate
  q_next = jnp.concatenate([ql[1:], ql[-1:]])
  link_next = frames.link
  link_prev = jnp.concatenate([jnp.zeros_like(link_next[:1]), link_next[:-1]])
  over = jnp.maximum(ql - soft_hi, 0.0) - jnp.maximum(soft_lo - ql, 0.0)
  wf = weights.foot * frames.foot_w[..., None]
  grad = (
      wf * jnp.einsum("...xa,...x->...a", jac, feet - frames.targets)
      + weights.default_pose * (ql - home)
      + weights.smoothness * (link_prev * (ql - q_prev) + link_next * (ql - q_next))
      + weights.joint_limit * over
  )
  diag = (
      weights.default_pose
      + weights.smoothness * (link_prev + link_next)
      + weights.joint_limit * (over != 0)
      + cfg.damping
  )
  hess = wf[..., None] * jnp.einsum("...xa,...xb->...ab", jac, jac) + diag[..., None] * jnp.eye(3)
  clearance = (jnp.einsum("nlx,nx->nl", feet, frames.up) + frames.lift[:, None])[..., None]  # [N, 4, 1]
  j_up = jnp.einsum("nlxa,nx->nla", jac, frames.up)  # d clearance / d q, [N, 4, 3]
  predicted = clearance - jnp.sum(j_up * _solve3(hess, grad), axis=-1, keepdims=True)
  floor = weights.ground * ((clearance < 0) | (predicted < 0))
  grad = grad + floor * clearance * j_up
  hess = hess + floor[..., None] * j_up[..., :, None] * j_up[..., None, :]
  step = -_solve3(hess, grad)
  blocked = ((ql <= lower + 1e-6) & (step < 0)) | ((ql >= upper - 1e-6) & (step > 0))
  free = (~blocked).astype(q.dtype)
  hess = hess * free[..., :, None] * free[..., None, :] + (1 - free)[..., None] * jnp.eye(3)
  step = -_solve3(hess, grad * free)
  step = step * jnp.minimum(1.0, cfg.max_step / jnp.maximum(jnp.abs(step).max(-1, keepdims=True), 1e-9))
  return jnp.clip(ql + step, lower, upper).reshape(q.shape)


def make_ik_solver(
    robot: robot_lib.RobotModel,
    weights: IKWeights = IKWeights(),
    config: IKConfig = IKConfig(),
    fk: kin.ForwardKinematics | None = None,
) -> Callable[..., np.ndarray]:
  """Builds ``solve(targets, up=None, lift=None, foot_weight=None, link=None, q_init=None) -> q [T, J]``.

  Args of ``solve`` (trunk frame, T frames): targets [T, 4, 3] foot-centre targets, m; up [T, 3] world +z
  and lift [T] root height minus foot radius, m, for the floor cost (default: no floor); foot_weight
  [T, 4] foot cost scale (default 1); link [T - 1] whether consecutive frames are joined by the smoothness
  cost (default all); q_init [T, J] start, rad (default home). Frames are solved
  ``config.chunk_frames`` at a time by one jitted program (the smoothness link at a chunk edge is dropped).
  """
  fk = fk or kin.make_forward_kinematics(robot)
  legs = make_robot_legs(robot, fk)
  lower, upper = legs.lower.copy(), legs.upper.copy()
  knee_upper = robot.spec.ik_knee_upper if config.knee_upper is None else config.knee_upper
  if robot.spec.joints_per_leg != JOINTS_PER_LEG:
    raise ValueError(f"robot {robot.spec.name}: the IK solves legs of {JOINTS_PER_LEG} joints, the spec has "
                     f"{robot.spec.joint_parts}")
  knees = slice(JOINTS_PER_LEG - 1, None, JOINTS_PER_LEG)
  if knee_upper is not None:
    upper[knees] = np.minimum(upper[knees], knee_upper)
  shape = lambda x: jnp.asarray(np.asarray(x).reshape(robot.spec.num_legs, JOINTS_PER_LEG), jnp.float32)  # noqa: E731
  margin = config.limit_margin
  bounds = tuple(shape(b) for b in (lower, upper, lower + margin, upper - margin, legs.home_q))
  chains = make_leg_chains(fk)

  @jax.jit
  def solve_chunk(q, frames):
    body = lambda _, q: _gauss_newton_step(chains, weights, config, bounds, q, frames)  # noqa: E731
    return jax.lax.fori_loop(0, config.iterations, body, q)

  home_feet = np.asarray(legs.hips + legs.neutral_feet, np.float32)

  def solve(targets, up=None, lift=None, foot_weight=None, link=None, q_init=None) -> np.ndarray:
    num, chunk = len(targets), config.chunk_frames
    padded = -(-num // chunk) * chunk

    def pad(x, default, fill):
      x = np.broadcast_to(default, (num,) + np.shape(fill)) if x is None else x
      x = np.asarray(x, np.float32)
      return np.concatenate([x, np.broadcast_to(fill, (padded - num,) + x.shape[1:])]).astype(np.float32)

    link = None if link is None else np.append(np.asarray(link, np.float32), 0.0)
    frames = IKFrames(
        targets=pad(targets, None, home_feet),
        foot_w=pad(foot_weight, 1.0, np.zeros(4)),
        up=pad(up, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])),
        lift=pad(lift, 1e3, 1e3),  # far above the feet: no floor cost
        link=pad(link, 1.0, 0.0)[:, None, None],
    )
    frames.link[num - 1] = 0.0  # not joined to the padding,
    frames.link[chunk - 1 :: chunk] = 0.0  # nor across chunk edges
    q0 = np.clip(pad(q_init, legs.home_q, legs.home_q), lower, upper).astype(np.float32)
    out = [
        solve_chunk(q0[s : s + chunk], IKFrames(*(f[s : s + chunk] for f in frames)))
        for s in range(0, padded, chunk)
    ]
    return np.asarray(jnp.concatenate(out), np.float64)[:num]

  return solve


# ------------------------------------------------------------------------------------------- world FK checks


def knee_heights(robot: robot_lib.RobotModel, root_pos: np.ndarray, root_quat: np.ndarray, q: np.ndarray) -> np.ndarray:
  """[T, 4] heights of the knee hinges (calf-body origins) above the floor, m (MuJoCo C kinematics)."""
  model, data = robot.model, mujoco.MjData(robot.model)
  calves = model.geom_bodyid[robot.foot_geom_ids]
  out = np.empty((len(q), 4))
  for t in range(len(q)):
    data.qpos[robot.root_qpos_adr : robot.root_qpos_adr + 3] = root_pos[t]
    data.qpos[robot.root_qpos_adr + 3 : robot.root_qpos_adr + 7] = root_quat[t]
    data.qpos[robot.joint_qpos_adr] = q[t]
    mujoco.mj_kinematics(model, data)
    out[t] = data.xpos[calves, 2]
  return out


def make_feet_fn(fk: kin.ForwardKinematics, chunk: int) -> Callable:
  """``feet(root_pos [T, 3], root_quat [T, 4], q [T, J]) -> [T, 4, 3]`` world feet, padded to chunks."""
  fn = jax.jit(lambda p, r, q: kin.foot_positions(fk, p, r, q))

  def feet(root_pos, root_quat, q):
    num = len(q)
    pad = lambda x: np.concatenate([x, np.repeat(x[-1:], -num % chunk, 0)]).astype(np.float32)  # noqa: E731
    p, r, j = pad(root_pos), pad(root_quat), pad(q)
    out = [fn(p[s : s + chunk], r[s : s + chunk], j[s : s + chunk]) for s in range(0, len(p), chunk)]
    return np.asarray(jnp.concatenate(out), np.float64)[:num]

  return feet
