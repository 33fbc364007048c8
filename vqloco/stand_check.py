"""``vqloco demo --stand``: the 20-second MJX check that a robot holds its home pose under PD.

Steps a batch of robots (any registered robot, vqloco.robots) in MJX under PD holding the home pose from a
perturbed start, and prints trunk heights and steps/s (compile time reported apart).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import envs, robots

# A robot stands when its trunk ends above this share of its home height (0.25 m for the Max's 0.3235 m).
STANDING_FRACTION = 0.77


MAX_ENVS = 4096  # envs of the stance check (memory grows with the batch)
MAX_SECONDS = 60.0  # simulated seconds of the stance check


@dataclasses.dataclass(frozen=True)
class StandCheckConfig:
  """Attributes: num_envs (batch), seconds (simulated), joint_noise (rad, initial perturbation), seed, robot
  (a registered name)."""

  num_envs: int = 64
  seconds: float = 2.0
  joint_noise: float = 0.1
  seed: int = 0
  robot: str = robots.DEFAULT_ROBOT

  def __post_init__(self):
    if isinstance(self.num_envs, bool) or not isinstance(self.num_envs, int) or not 1 <= self.num_envs <= MAX_ENVS:
      raise ValueError(f"DemoConfig.num_envs (--num-envs) must be an int in [1, {MAX_ENVS}], got {self.num_envs!r}")
    if not 0 < self.seconds <= MAX_SECONDS:
      raise ValueError(f"DemoConfig.seconds (--seconds) must be in (0, {MAX_SECONDS:g}] s, got {self.seconds!r}")
    if not 0 <= self.joint_noise < 1:
      raise ValueError(f"DemoConfig.joint_noise must be in [0, 1) rad, got {self.joint_noise!r}")


def run_stand_check(config: StandCheckConfig, print_fn=print) -> dict:
  """Holds the home pose under PD for ``config.seconds`` in a batch of MJX envs; returns the measurements
  (standing: every trunk above ``STANDING_FRACTION`` of its home height at the end)."""
  physics = envs.make_physics(robot=config.robot)
  robot = physics.robot
  steps = int(round(config.seconds / physics.control_dt))
  key = jax.random.PRNGKey(config.seed)
  home = jnp.asarray(robot.home_qpos)
  noise = config.joint_noise * jax.random.normal(key, (config.num_envs, robot.num_joints))
  qpos = jnp.tile(home, (config.num_envs, 1)).at[:, robot.joint_qpos_adr].add(noise)
  params = envs.PDParams.nominal(physics.pd, robot)
  target = jnp.asarray(robot.home_joint_angles)

  def rollout(data):
    def body(d, _):
      d = jax.vmap(lambda x: envs.step_action(physics, x, target, "absolute", params))(d)
      return d, d.qpos[:, robot.root_qpos_adr + 2]

    return jax.lax.scan(body, data, None, length=steps)

  print_fn(f"robot: {robot.model.nu} actuators, {robot.total_mass:.2f} kg, home height {robot.home_height:.3f} m; "
           f"control {1 / physics.control_dt:.0f} Hz x {physics.n_substeps} substeps")
  data = jax.jit(jax.vmap(lambda q: envs.make_data(physics, q)))(qpos)
  t0 = time.perf_counter()
  compiled = jax.jit(rollout).lower(data).compile()
  compile_s = time.perf_counter() - t0
  t0 = time.perf_counter()
  _, heights = jax.block_until_ready(compiled(data))
  run_s = time.perf_counter() - t0
  heights = np.asarray(heights)  # [steps, num_envs]
  control_sps = steps * config.num_envs / run_s
  result = dict(
      num_envs=config.num_envs, seconds=config.seconds, compile_s=compile_s, run_s=run_s,
      env_steps_per_s=control_sps, physics_steps_per_s=control_sps * physics.n_substeps,
      final_height_mean=float(heights[-1].mean()), final_height_min=float(heights[-1].min()),
      final_height_max=float(heights[-1].max()), home_height=robot.home_height,
      all_standing=bool((heights[-1] > STANDING_FRACTION * robot.home_height).all()),
  )
  for t in np.linspace(0, steps - 1, 5).astype(int):
    row = heights[t]
    print_fn(f"  t={(t + 1) * physics.control_dt:4.2f} s  trunk height mean {row.mean():.3f}  "
             f"min {row.min():.3f}  max {row.max():.3f} m")
  print_fn(f"{config.num_envs} envs x {config.seconds:g} s: compile {compile_s:.1f} s, run {run_s:.2f} s -> "
           f"{control_sps:,.0f} control steps/s ({result['physics_steps_per_s']:,.0f} physics steps/s)")
  return result
