"""Exported policies driving robots in native MuJoCo: stage-1 clips and stage-2 commands, recorded per step.

The policy runs through vqloco.deploy (NumPy or ONNX Runtime, never JAX) exactly as a robot program would:
measure, build the input, act, turn the action into PD targets, hold them for one control step
(vqloco.sim2sim.native). Episodes run their whole horizon; falls are found afterwards from the recorded
states by the training env's own tests (vqloco.sim2sim.metrics), so every robot of a batch steps in lockstep.
"""

from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import numpy as np

from vqloco.deploy import frames
from vqloco.deploy.bundle import ExportedPolicy
from vqloco.deploy.controller import Controller, Measurement, clip_task, command_task
from vqloco.deploy.reference import ClipReference
from vqloco.sim2sim.native import NativeConfig, NativeSim

TaskFn = Callable[[int, Measurement], np.ndarray]


class NativeRecord(NamedTuple):
  """A batch of native episodes, T control steps, B robots.

  Attributes:
    qpos: [T + 1, B, nq] MuJoCo qpos at every control tick (row 0: the initial state).
    qvel: [T + 1, B, nv].
    action: [T, B, 12] policy outputs (policy units).
    code: [T, B] int codes the policy chose.
    failed: [T, B] bool: the simulation diverged during (or before) the step.
    obs: [T, B, N] policy inputs, or None when not recorded.
  """

  qpos: np.ndarray
  qvel: np.ndarray
  action: np.ndarray
  code: np.ndarray
  failed: np.ndarray
  obs: np.ndarray | None


def run_native(
    exported: ExportedPolicy,
    sim: NativeSim,
    qpos0: np.ndarray,
    qvel0: np.ndarray,
    num_steps: int,
    task_fn: TaskFn,
    record_obs: bool = False,
) -> NativeRecord:
  """Runs the exported policy on every robot of ``sim`` from (qpos0 [B, nq], qvel0 [B, nv]) for ``num_steps``
  control steps; ``task_fn(step, measurement)`` gives the task input [B, F] of each step."""
  sim.reset(qpos0, qvel0)
  b = sim.nsim
  controller = Controller(exported, b)
  qpos, qvel = [sim.qpos.copy()], [sim.qvel.copy()]
  actions, codes, failed, inputs = [], [], [], []
  _, measured = sim.measure()
  controller.reset(measured)
  for step in range(num_steps):
    if step:
      _, measured = sim.measure()
    decision = controller.step(measured, task_fn(step, measured))
    sim.advance(decision.q_target, decision.qd_target)
    qpos.append(sim.qpos.copy())
    qvel.append(sim.qvel.copy())
    actions.append(decision.action)
    codes.append(decision.code)
    failed.append(sim.failed.copy())
    if record_obs:
      inputs.append(decision.obs)
  return NativeRecord(qpos=np.stack(qpos), qvel=np.stack(qvel), action=np.stack(actions),
                      code=np.stack(codes), failed=np.stack(failed),
                      obs=np.stack(inputs) if record_obs else None)


def reference_start(sim: NativeSim, clips: Sequence[ClipReference]) -> tuple[np.ndarray, np.ndarray]:
  """(qpos [B, nq], qvel [B, nv]) of each clip's reference state at t = 0 (the training env's reset)."""
  r = sim.robot
  a, v = r.root_qpos_adr, r.root_qvel_adr
  qpos = np.tile(r.home_qpos, (len(clips), 1))
  qvel = np.zeros((len(clips), sim.model.nv))
  for b, clip in enumerate(clips):
    pos, quat, joints = clip.pose(0)
    qpos[b, a : a + 3], qpos[b, a + 3 : a + 7], qpos[b, r.joint_qpos_adr] = pos, quat, joints
    qvel[b, v : v + 3], qvel[b, v + 3 : v + 6] = clip.root_lin_vel[0], clip.body_ang_vel(0)
    qvel[b, r.joint_qvel_adr] = clip.joint_vel[0]
  return qpos, qvel


def home_start(sim: NativeSim, headings: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """(qpos [B, nq], qvel [B, nv]): the home keyframe at rest facing ``headings`` [B] rad (stage-2 reset)."""
  r = sim.robot
  qpos = np.tile(r.home_qpos, (len(headings), 1))
  qpos[:, r.root_qpos_adr + 3 : r.root_qpos_adr + 7] = frames.quat_from_yaw(np.asarray(headings, np.float64))
  return qpos, np.zeros((len(headings), sim.model.nv))


def run_clips(exported: ExportedPolicy, config: NativeConfig, clip_names: Sequence[str],
              record_obs: bool = False, max_steps: int | None = None) -> tuple[NativeRecord, list[ClipReference]]:
  """Robot b tracks clip ``clip_names[b]`` from its first frame for the longest clip's episode (at most
  ``max_steps`` control steps)."""
  if exported.reference is None:
    raise ValueError(f"{exported.directory} holds a stage-{exported.spec.stage} policy; clips need stage 1")
  clips = [exported.reference[name] for name in clip_names]
  sim = NativeSim(len(clips), config, exported.spec.pd, exported.spec.control_dt)
  qpos, qvel = reference_start(sim, clips)
  steps = max(c.steps for c in clips) if max_steps is None else min(max(c.steps for c in clips), max_steps)
  record = run_native(exported, sim, qpos, qvel, steps, lambda k, m: clip_task(clips, k, m), record_obs)
  return record, clips


def run_commands(exported: ExportedPolicy, config: NativeConfig, commands: np.ndarray, headings: np.ndarray,
                 record_obs: bool = False) -> NativeRecord:
  """Robot b starts at rest facing ``headings[b]`` and follows ``commands[:, b]`` ([T, B, 3]: direction rad,
  speed m/s, height m per control step)."""
  if exported.spec.stage != 2:
    raise ValueError(f"{exported.directory} holds a stage-1 policy; commands (--stick) need stage 2")
  commands = np.asarray(commands, np.float64)
  sim = NativeSim(commands.shape[1], config, exported.spec.pd, exported.spec.control_dt)
  qpos, qvel = home_start(sim, headings)
  return run_native(exported, sim, qpos, qvel, commands.shape[0], lambda k, m: command_task(commands[k], m),
                    record_obs)
