"""Measures how MJCF solver options change bare ``mjx.step`` throughput and PD stance stability.

For each variant: physics steps/s of ``jit(vmap(mjx.step))`` scanned over 100 steps at a batch size, native
MuJoCo (``mujoco.rollout``, all cores) on the same model in the same run, and the trunk height after 2 s
of PD holding the home pose (native MuJoCo).

  python benchmarks/solver_options.py --batch 256 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

import vqloco  # noqa: F401  (XLA flags, compile cache)
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from vqloco import paths, robot as robot_lib
from vqloco._runtime import import_mjx

mjx = import_mjx()

VARIANTS = {
    # name: (option overrides, frictionloss, joint limits on)
    "default(newton,it1,ls5)": (dict(iterations=1, ls_iterations=5), 0.0, True),
    "newton,it4,ls5": (dict(iterations=4, ls_iterations=5), 0.0, True),
    "newton,it1,ls5,no-limits": (dict(iterations=1, ls_iterations=5), 0.0, False),
    "newton,it1,ls5,frictionloss0.5": (dict(iterations=1, ls_iterations=5), 0.5, True),
    "cg,it2,ls5": (dict(iterations=2, ls_iterations=5, solver=mujoco.mjtSolver.mjSOL_CG), 0.0, True),
    "elliptic,it1,ls5": (dict(iterations=1, ls_iterations=5, cone=mujoco.mjtCone.mjCONE_ELLIPTIC), 0.0, True),
}


def build(options: dict, frictionloss: float, limits: bool) -> mujoco.MjModel:
  spec = mujoco.MjSpec.from_file(str(paths.scene_xml()))
  for key, value in options.items():
    setattr(spec.option, key, value)
  for joint in spec.joints:
    if joint.type == mujoco.mjtJoint.mjJNT_HINGE:
      joint.frictionloss = frictionloss
      if not limits:
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
  return spec.compile()


def stance_height(model: mujoco.MjModel, seconds: float = 2.0) -> float:
  robot = robot_lib.make_robot(model)
  pd = robot_lib.PDConfig()
  data = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, data, 0)
  q0 = robot.home_joint_angles
  for _ in range(int(seconds / model.opt.timestep)):
    q, qd = data.qpos[robot.joint_qpos_adr], data.qvel[robot.joint_qvel_adr]
    data.ctrl[robot.actuator_ids] = np.clip(pd.kp * (q0 - q) - pd.kd * qd, -18, 18)
    mujoco.mj_step(model, data)
  return float(data.qpos[2])


def mjx_steps_per_s(model: mujoco.MjModel, batch: int, steps: int = 100) -> tuple[float, float]:
  mx = mjx.put_model(model)
  qpos0 = jnp.asarray(model.key_qpos[0])

  def init(i):
    d = mjx.make_data(mx)
    return d.replace(qpos=qpos0, time=jnp.zeros((), jnp.float32))

  data = jax.vmap(init)(jnp.arange(batch))

  @jax.jit
  def run(d):
    def body(d, _):
      return jax.vmap(lambda x: mjx.step(mx, x))(d), None

    return jax.lax.scan(body, d, None, length=steps)[0]

  t0 = time.perf_counter()
  compiled = run.lower(data).compile()
  compile_s = time.perf_counter() - t0
  jax.block_until_ready(compiled(data))
  t0 = time.perf_counter()
  jax.block_until_ready(compiled(data))
  return batch * steps / (time.perf_counter() - t0), compile_s


def native_steps_per_s(model: mujoco.MjModel, batch: int, steps: int = 100) -> float:
  data = [mujoco.MjData(model) for _ in range(os.cpu_count() or 1)]
  state0 = np.zeros((batch, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
  d = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, d, 0)
  mujoco.mj_getState(model, d, state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
  state0[:] = state0[0]
  ctrl = np.zeros((batch, steps, model.nu))
  with rollout.Rollout(nthread=len(data)) as r:
    r.rollout([model] * batch, data, state0, ctrl)
    t0 = time.perf_counter()
    r.rollout([model] * batch, data, state0, ctrl)
    return batch * steps / (time.perf_counter() - t0)


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--batch", type=int, default=256)
  parser.add_argument("--json", default=None)
  args = parser.parse_args()
  rows = []
  for name, (options, frictionloss, limits) in VARIANTS.items():
    model = build(options, frictionloss, limits)
    sps, compile_s = mjx_steps_per_s(model, args.batch)
    native = native_steps_per_s(model, args.batch)
    row = dict(
        variant=name, batch=args.batch, mjx_physics_steps_per_s=sps, native_physics_steps_per_s=native,
        mjx_over_native=sps / native, compile_s=compile_s, stance_height_m=stance_height(model),
    )
    rows.append(row)
    print(f"{name:34s} mjx {sps:9.0f}/s  native {native:9.0f}/s  ratio {sps / native:.3f}  "
          f"compile {compile_s:5.1f}s  stance {row['stance_height_m']:.4f} m", flush=True)
  if args.json:
    with open(args.json, "w") as f:
      json.dump(dict(results=rows), f, indent=2)


if __name__ == "__main__":
  main()
