"""Throughput of the stage-1 imitation env against the bare MJX physics it contains and native MuJoCo.

For each batch size, in one run on the same model:

* env: ``jit(scan(vmap(ImitationEnv.step)))`` over ``--steps`` control steps (default config: randomization,
  obstacles, in-step auto-reset all on; zero Δq̇ actions, so episodes end and reset as in early training);
* bare MJX: ``jit(scan(vmap(mjx.step)))`` over the same number of physics steps (steps × substeps) from the
  env's reset states;
* native MuJoCo: ``mujoco.rollout`` of the same model, same batch and physics steps, one thread per core.

Compilation (``lower().compile()``) is timed apart from running (best of ``--repeats``). Prints a table and
writes ``--json OUT``: ``{"meta": {...}, "results": [{batch, env_steps_per_s, env_physics_steps_per_s,
mjx_physics_steps_per_s, native_physics_steps_per_s, env_over_mjx, mjx_over_native, compile_s,
mjx_compile_s}, ...]}``. The goal is env_over_mjx >= 1 / 1.3 (the env costs at most 1.3x its physics).
Compile times include hits of vqloco's persistent compilation cache; run with ``VQLOCO_JAX_CACHE=off`` for
cold compile times.

  python benchmarks/env_step.py --batch 64 256 1024 --json env_step.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import vqloco  # noqa: F401  (XLA flags, compile cache)
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from vqloco import paths
from vqloco import robot as robot_lib
from vqloco._runtime import import_mjx
from vqloco.envs import imitation
from vqloco.motion.clip import MotionLibrary

mjx = import_mjx()


def load_library(kind: str, robot: robot_lib.RobotModel) -> tuple[str, MotionLibrary]:
  """(kind used, library): the Max clips of the shared data (``max``), the built-in library
  (``builtin``), or ``auto`` (max when the shared data is there)."""
  if kind == "auto":
    kind = "max" if paths.shared_data_dir() is not None else "builtin"
  if kind == "max":
    from vqloco.motion import formats  # noqa: PLC0415

    folder = paths.shared_data_dir()
    if folder is None:
      raise FileNotFoundError(
          f"--library max needs the shared data (${paths.DATA_ENV_VAR} or ../shared/data)"
      )
    files = sorted((folder / "lifelike_max_motions").glob("*_ret.txt"))
    return kind, MotionLibrary.from_clips([formats.load_max_json(f) for f in files], robot)
  from vqloco.motion import builtin  # noqa: PLC0415

  return kind, builtin.builtin_library(robot)


def _timed(compiled, *args, repeats: int) -> float:
  """Best wall time of ``repeats`` runs after one warm-up, s."""
  jax.block_until_ready(compiled(*args))
  best = float("inf")
  for _ in range(repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    best = min(best, time.perf_counter() - t0)
  return best


def env_rate(
    env: imitation.ImitationEnv, batch: int, steps: int, repeats: int
) -> tuple[float, float, imitation.ImitationState]:
  """(control steps/s over the batch, compile s, reset states)."""
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
  actions = jnp.zeros((batch, env.action_size))

  def run(s):
    return jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, actions), None), s, None, length=steps)[0]

  t0 = time.perf_counter()
  compiled = jax.jit(run).lower(state).compile()
  compile_s = time.perf_counter() - t0
  return batch * steps / _timed(compiled, state, repeats=repeats), compile_s, state


def mjx_rate(model: "mjx.Model", data: "mjx.Data", steps: int, repeats: int) -> tuple[float, float]:
  """(bare mjx.step physics steps/s over the batch, compile s) from batched ``data``."""
  batch = data.qpos.shape[0]

  def run(d):
    def body(d, _):
      return jax.vmap(lambda x: mjx.step(model, x))(d), None

    return jax.lax.scan(body, d, None, length=steps)[0]

  t0 = time.perf_counter()
  compiled = jax.jit(run).lower(data).compile()
  compile_s = time.perf_counter() - t0
  return batch * steps / _timed(compiled, data, repeats=repeats), compile_s


def native_rate(model: mujoco.MjModel, batch: int, steps: int, repeats: int) -> float:
  """Native MuJoCo physics steps/s (``mujoco.rollout``, one thread per core) from the home keyframe."""
  nthread = os.cpu_count() or 1
  datas = [mujoco.MjData(model) for _ in range(nthread)]
  spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
  d = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, d, 0)
  state0 = np.zeros(mujoco.mj_stateSize(model, spec))
  mujoco.mj_getState(model, d, state0, spec)
  state0 = np.tile(state0, (batch, 1))
  ctrl = np.zeros((batch, steps, model.nu))
  best = float("inf")
  with rollout.Rollout(nthread=nthread) as r:
    r.rollout([model] * batch, datas, state0, ctrl)
    for _ in range(repeats):
      t0 = time.perf_counter()
      r.rollout([model] * batch, datas, state0, ctrl)
      best = min(best, time.perf_counter() - t0)
  return batch * steps / best


def solver_meta(model: mujoco.MjModel) -> dict:
  opt = model.opt
  return dict(
      solver=mujoco.mjtSolver(opt.solver).name,
      iterations=int(opt.iterations),
      ls_iterations=int(opt.ls_iterations),
      cone=mujoco.mjtCone(opt.cone).name,
      integrator=mujoco.mjtIntegrator(opt.integrator).name,
      timestep=float(opt.timestep),
      colliding_geom_pairs="feet-floor only (4 contacts)",
  )


def main():
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--batch", type=int, nargs="+", default=[64, 256, 1024])
  parser.add_argument("--steps", type=int, default=50, help="control steps per timed run")
  parser.add_argument("--repeats", type=int, default=3)
  parser.add_argument("--library", choices=("auto", "max", "builtin"), default="auto")
  parser.add_argument("--json", default=None, help="write the results here")
  args = parser.parse_args()

  robot = robot_lib.make_robot()
  kind, lib = load_library(args.library, robot)
  env = imitation.ImitationEnv(lib)
  physics = env.physics
  substeps = physics.n_substeps
  meta = dict(
      library=f"{kind} ({lib.num_clips} clips)", control_steps=args.steps, substeps=substeps,
      cpu_count=os.cpu_count(), platform=platform.platform(), jax=jax.__version__,
      mujoco=mujoco.__version__, devices=[str(d) for d in jax.devices()],
      xla_flags=os.environ.get("XLA_FLAGS"),
      **solver_meta(robot.model),
  )
  print(json.dumps(meta, indent=1))
  rows = []
  header = f"{'batch':>6} {'env steps/s':>12} {'env phys/s':>12} {'mjx phys/s':>12} {'native/s':>12} " \
           f"{'env/mjx':>8} {'mjx/nat':>8} {'compile s':>9}"
  print(header, flush=True)
  for batch in args.batch:
    env_sps, compile_s, state = env_rate(env, batch, args.steps, args.repeats)
    physics_steps = args.steps * substeps
    mjx_sps, mjx_compile_s = mjx_rate(physics.mjx_model, state.pipeline_state, physics_steps, args.repeats)
    native_sps = native_rate(robot.model, batch, physics_steps, args.repeats)
    row = dict(
        batch=batch,
        env_steps_per_s=env_sps,
        env_physics_steps_per_s=env_sps * substeps,
        mjx_physics_steps_per_s=mjx_sps,
        native_physics_steps_per_s=native_sps,
        env_over_mjx=env_sps * substeps / mjx_sps,
        mjx_over_native=mjx_sps / native_sps,
        compile_s=compile_s,
        mjx_compile_s=mjx_compile_s,
    )
    rows.append(row)
    print(f"{batch:6d} {env_sps:12.0f} {row['env_physics_steps_per_s']:12.0f} {mjx_sps:12.0f} "
          f"{native_sps:12.0f} {row['env_over_mjx']:8.3f} {row['mjx_over_native']:8.3f} {compile_s:9.1f}",
          flush=True)
  if args.json:
    with open(args.json, "w") as f:
      json.dump(dict(meta=meta, results=rows), f, indent=2)
    print(f"wrote {args.json}")


if __name__ == "__main__":
  main()
