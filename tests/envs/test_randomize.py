"""Domain randomization: ranges, per-env variety, the evaluation switch, push schedule, latency, and the
effect of the randomized model fields on MJX."""

from __future__ import annotations

import vqloco  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco.envs import randomize
from vqloco._runtime import import_mjx

mjx = import_mjx()
PD = robot_lib.PDConfig()
SCALE = np.ones(12)  # the Max's per-actuator torque scale (every joint at the nominal limit)
NUM_ENVS = 512
FULL = randomize.RandomizationConfig(max_latency_steps=2, trunk_mass_fraction=0.1, pd_gain_fraction=0.1)


def _sample(config, n=NUM_ENVS, seed=0):
  keys = jax.random.split(jax.random.PRNGKey(seed), n)
  return jax.vmap(lambda k: randomize.sample_params(config, PD, 1.0, k, SCALE))(keys)


def test_paper_ranges_and_variety_between_envs():
  p = _sample(randomize.RandomizationConfig())
  fric, tau = np.asarray(p.friction), np.asarray(p.torque_limit)
  assert fric.shape == (NUM_ENVS,) and tau.shape == (NUM_ENVS, 12)
  assert 0.9 <= fric.min() and fric.max() <= 2.0
  assert 16.0 <= tau.min() and tau.max() <= 20.0
  # Uniform: mean (0.9 + 2.0) / 2 = 1.45, std 1.1 / sqrt(12) = 0.318; limits mean 18, std 4 / sqrt(12) = 1.155.
  assert fric.mean() == pytest.approx(1.45, abs=0.05) and fric.std() == pytest.approx(0.318, abs=0.03)
  assert tau.mean() == pytest.approx(18.0, abs=0.1) and tau.std() == pytest.approx(1.155, abs=0.05)
  assert len(np.unique(fric)) >= NUM_ENVS - 2  # envs differ (float32 ties are possible, but rare)
  assert len(np.unique(tau, axis=0)) == NUM_ENVS
  assert np.all(np.std(tau, axis=1) > 0)  # per actuator, not per env
  # Optional parts are off by default.
  np.testing.assert_array_equal(p.kp, PD.kp)
  np.testing.assert_array_equal(p.trunk_mass_scale, 1.0)
  np.testing.assert_array_equal(p.latency_steps, 0)


def test_optional_ranges_when_on():
  p = _sample(FULL)
  kp_scale, kd_scale = np.asarray(p.kp) / PD.kp, np.asarray(p.kd) / PD.kd
  mass = np.asarray(p.trunk_mass_scale)
  for x in (kp_scale, kd_scale, mass):
    assert 0.9 <= x.min() < 0.92 and 1.08 < x.max() <= 1.1
  assert set(np.unique(p.latency_steps).tolist()) == {0, 1, 2}


def test_disabled_gives_nominal_values_and_no_push():
  config = FULL.disabled()
  p = _sample(config, n=4)
  np.testing.assert_array_equal(p.friction, 1.0)
  np.testing.assert_array_equal(p.torque_limit, PD.torque_limit)
  np.testing.assert_array_equal(p.kp, PD.kp)
  np.testing.assert_array_equal(p.latency_steps, 0)
  first = jax.tree.map(lambda x: x[0], p)
  pushed = randomize.update_push(config, PD.control_dt, first, 0, jax.random.PRNGKey(0))
  np.testing.assert_array_equal(pushed.push_force, 0.0)


def test_push_schedule_magnitude_and_direction():
  config = randomize.RandomizationConfig(push_period_s=1.0)
  period, duration = randomize.push_schedule(config, PD.control_dt)
  assert (period, duration) == (30, 6)  # 1 s and 0.2 s at 30 Hz

  def run(params, key):
    def body(p, step):
      p = randomize.update_push(config, PD.control_dt, p, step, jax.random.fold_in(key, step))
      return p, p.push_force

    return jax.lax.scan(body, params, jnp.arange(120))[1]

  params = _sample(config, n=256, seed=1)
  forces = np.asarray(jax.jit(jax.vmap(run))(params, jax.random.split(jax.random.PRNGKey(2), 256)))
  active = np.linalg.norm(forces, axis=-1) > 0
  assert np.all(active.sum(axis=1) == 4 * duration)  # 120 steps = 4 pushes of 6 steps each
  # Within a push the force is constant; pushes of one env differ.
  phase = (np.arange(120)[None] + np.asarray(params.push_phase)[:, None]) % period
  np.testing.assert_array_equal(active, phase < duration)
  starts = forces[phase == 0]
  mag = np.linalg.norm(starts, axis=-1)
  assert mag.max() <= 10.0 and mag.mean() == pytest.approx(5.0, abs=0.3)  # U(0, 10): mean 5
  unit = starts / mag[:, None]
  np.testing.assert_allclose(unit.mean(axis=0), 0.0, atol=0.06)  # uniform on the sphere: mean 0
  np.testing.assert_allclose((unit**2).mean(axis=0), 1 / 3, atol=0.04)  # and E[u_i^2] = 1/3
  assert len(np.unique(np.asarray(params.push_phase))) > 20  # envs are not pushed in sync


def test_delayed_action_picks_the_right_step():
  prev = jnp.arange(3)[:, None] * jnp.ones((3, 12))  # rows a_{t-3} = 0, a_{t-2} = 1, a_{t-1} = 2
  action = jnp.full(12, 3.0)
  for latency, expected in ((0, 3.0), (1, 2.0), (2, 1.0)):
    np.testing.assert_array_equal(randomize.delayed_action(prev, action, jnp.asarray(latency)), expected)


def test_friction_and_mass_reach_mjx(physics):
  robot, model = physics.robot, physics.mjx_model
  params = randomize.nominal_params(PD, 1.0, SCALE).replace(
      friction=jnp.asarray(1.7), trunk_mass_scale=jnp.asarray(1.1)
  )
  randomized = randomize.apply_to_model(model, params, robot)
  data = mjx.make_data(model).replace(qpos=jnp.asarray(robot.home_qpos))
  fwd = jax.jit(mjx.forward)
  nominal_data, rand_data = fwd(model, data), fwd(randomized, data)
  friction = np.asarray(rand_data._impl.contact.friction)  # [4 foot-floor pairs, 5]
  np.testing.assert_allclose(friction[:, 0], 1.7, rtol=1e-6)  # max(floor 1.7, foot 0.8)
  np.testing.assert_allclose(np.asarray(nominal_data._impl.contact.friction)[:, 0], 1.0)
  # Gravity bias on the root z dof grows by 10 % of the trunk mass times g.
  trunk_mass = float(robot.model.body_mass[robot.trunk_body_id])
  extra = float(rand_data.qfrc_bias[2] - nominal_data.qfrc_bias[2])
  assert extra == pytest.approx(0.1 * trunk_mass * 9.81, rel=1e-3)


def test_critic_vector_size_and_per_joint_torque_scale():
  vec = randomize.params_vector(randomize.nominal_params(PD, 1.0, SCALE), PD, SCALE)
  assert vec.shape == (randomize.params_vector_size(12),) == (42,)
  np.testing.assert_array_equal(vec[1:13], 1.0)  # torque limit over the nominal one
  # A robot whose knees have twice the nominal limit (as the Go2's 45 vs 24 N m): limits and ranges scale
  # per actuator, the critic still sees 1 at nominal.
  scale = np.tile([1.0, 1.0, 2.0], 4)
  nominal = randomize.nominal_params(PD, 1.0, scale)
  np.testing.assert_allclose(nominal.torque_limit, PD.torque_limit * scale)
  np.testing.assert_allclose(randomize.params_vector(nominal, PD, scale)[1:13], 1.0)
  tau = np.asarray(jax.vmap(lambda k: randomize.sample_params(randomize.RandomizationConfig(), PD, 1.0, k, scale))(
      jax.random.split(jax.random.PRNGKey(0), 256)).torque_limit)
  lo, hi = randomize.RandomizationConfig().torque_limit_range
  assert np.all(tau[:, 2::3] >= 2 * lo) and np.all(tau[:, 2::3] <= 2 * hi) and np.all(tau[:, 0::3] <= hi)


def test_bad_config_raises(robot):
  with pytest.raises(ValueError, match="friction_range"):
    randomize.RandomizationConfig(friction_range=(2.0, 1.0))
  with pytest.raises(ValueError, match="max_latency_steps"):
    randomize.RandomizationConfig(max_latency_steps=3)
  with pytest.raises(ValueError, match="push_duration_s"):
    randomize.RandomizationConfig(push_duration_s=3.0, push_period_s=2.0)
  with pytest.raises(ValueError, match="foot friction"):
    randomize.check_friction_range(randomize.RandomizationConfig(friction_range=(0.5, 2.0)), robot)
  randomize.check_friction_range(randomize.RandomizationConfig(), robot)


def test_friction_power_skews_draws_to_the_slippery_end():
  keys = jax.random.split(jax.random.PRNGKey(3), 20_000)
  draw = jax.jit(jax.vmap(randomize.sample_friction, in_axes=(0, None, None, None)), static_argnums=3)
  uniform, skewed = np.asarray(draw(keys, 0.9, 2.0, 1.0)), np.asarray(draw(keys, 0.9, 2.0, 2.0))
  # power 1 is jax's uniform draw bit for bit (runs saved before the option existed replay unchanged).
  np.testing.assert_array_equal(uniform, np.asarray(jax.vmap(
      lambda k: jax.random.uniform(k, (), minval=0.9, maxval=2.0))(keys)))
  for values in (uniform, skewed):
    assert 0.9 <= values.min() and values.max() <= 2.0
  # P(f < 1.2) = ((1.2 - 0.9) / 1.1)^(1/p): 0.273 uniform, 0.522 at p = 2; medians 1.45 and 1.175.
  assert np.mean(uniform < 1.2) == pytest.approx(0.273, abs=0.01)
  assert np.mean(skewed < 1.2) == pytest.approx(0.522, abs=0.01)
  assert np.median(skewed) == pytest.approx(1.175, abs=0.01)
  with pytest.raises(ValueError, match="friction_power"):
    randomize.RandomizationConfig(friction_power=0.0)
