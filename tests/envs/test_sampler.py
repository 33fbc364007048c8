"""Prioritized clip sampling: scores, updates from finished episodes, and draw frequencies (χ² test)."""

from __future__ import annotations

import dataclasses

import vqloco  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from vqloco.envs import sampler as sampler_lib

NUM_DRAWS = 200_000


def _state(normalized_return=None, mean_reward=None, weights=None) -> sampler_lib.SamplerState:
  n = len(normalized_return if normalized_return is not None else mean_reward)
  state = sampler_lib.make_sampler_state(jnp.ones(n) if weights is None else jnp.asarray(weights))
  if normalized_return is not None:
    state = state.replace(normalized_return=jnp.asarray(normalized_return, jnp.float32))
  if mean_reward is not None:
    state = state.replace(mean_reward=jnp.asarray(mean_reward, jnp.float32))
  return state


@pytest.fixture(scope="module")
def draw_fn():
  def draw(config, state, key):
    keys = jax.random.split(key, NUM_DRAWS)
    return jax.vmap(lambda k: sampler_lib.sample_clip(config, state, k))(keys)

  return jax.jit(draw, static_argnums=0)


def test_inverse_return_scores_with_floor():
  config = sampler_lib.SamplerConfig(mode="inverse_return", floor=0.05)
  state = _state(normalized_return=[0.9, 0.5, 0.2, 0.01, 0.3])
  # 1/0.9, 1/0.5, 1/0.2, 1/max(0.01, 0.05), 1/0.3
  np.testing.assert_allclose(
      sampler_lib.compute_clip_scores(config, state), [1.111111, 2.0, 5.0, 20.0, 3.333333], rtol=1e-5
  )


def test_one_minus_reward_cubed_and_uniform_scores():
  state = _state(mean_reward=[0.0, 0.5, 0.9, 1.0])
  cubed = sampler_lib.SamplerConfig(mode="one_minus_reward_cubed", floor=0.05)
  # (1-0)^3, (0.5)^3, max(0.1^3, 0.05), max(0, 0.05)
  np.testing.assert_allclose(
      sampler_lib.compute_clip_scores(cubed, state), [1.0, 0.125, 0.05, 0.05], rtol=1e-5
  )
  uniform = sampler_lib.SamplerConfig(mode="uniform")
  np.testing.assert_allclose(sampler_lib.compute_clip_probabilities(uniform, state), [0.25] * 4)


def test_draw_frequencies_match_scores_chi_squared(draw_fn):
  config = sampler_lib.SamplerConfig(mode="inverse_return", floor=0.05)
  state = _state(normalized_return=[0.9, 0.5, 0.2, 0.01, 0.3])
  probs = np.asarray(sampler_lib.compute_clip_probabilities(config, state), np.float64)
  probs /= probs.sum()
  draws = np.asarray(draw_fn(config, state, jax.random.PRNGKey(0)))
  counts = np.bincount(draws, minlength=5)
  chi2, p_value = stats.chisquare(counts, NUM_DRAWS * probs)
  print(f"chi2={chi2:.2f} (df=4), p={p_value:.3f}, counts={counts.tolist()}")
  assert p_value > 1e-3  # df = 4: chi2 < 18.47
  # The test has power: the same draws are far from uniform.
  chi2_uniform, _ = stats.chisquare(counts, np.full(5, NUM_DRAWS / 5))
  assert chi2_uniform > 1e4


def test_zero_weight_clip_is_never_drawn(draw_fn):
  config = sampler_lib.SamplerConfig(mode="uniform")
  state = _state(normalized_return=[0.5, 0.5, 0.5], weights=[1.0, 0.0, 3.0])
  counts = np.bincount(np.asarray(draw_fn(config, state, jax.random.PRNGKey(1))), minlength=3)
  assert counts[1] == 0
  assert counts[2] / NUM_DRAWS == pytest.approx(0.75, abs=0.005)


def test_record_and_update_from_finished_episodes():
  config = sampler_lib.SamplerConfig(smoothing=0.5)
  tally = sampler_lib.make_tally(3)
  tally = sampler_lib.record_episode(tally, 1, 0.4, 0.6, jnp.array(True))
  tally = sampler_lib.record_episode(tally, 1, 0.8, 0.8, jnp.array(True))
  tally = sampler_lib.record_episode(tally, 2, 0.9, 0.9, jnp.array(False))  # not finished: ignored
  np.testing.assert_allclose(tally.count, [0, 2, 0])
  state = sampler_lib.update_sampler(config, _state(normalized_return=[0.0, 0.0, 0.0]), tally)
  # First batch of clip 1 sets its mean directly: (0.4 + 0.8) / 2 = 0.6, mean reward 0.7.
  np.testing.assert_allclose(state.normalized_return, [0.0, 0.6, 0.0], atol=1e-6)
  np.testing.assert_allclose(state.mean_reward, [0.0, 0.7, 0.0], atol=1e-6)
  tally2 = sampler_lib.record_episode(sampler_lib.make_tally(3), 1, 0.2, 0.1, jnp.array(True))
  state = sampler_lib.update_sampler(config, state, tally2)
  # Later batches blend: 0.6 + 0.5 (0.2 - 0.6) = 0.4; 0.7 + 0.5 (0.1 - 0.7) = 0.4.
  np.testing.assert_allclose(state.normalized_return, [0.0, 0.4, 0.0], atol=1e-6)
  np.testing.assert_allclose(state.mean_reward, [0.0, 0.4, 0.0], atol=1e-6)
  np.testing.assert_allclose(state.episodes, [0, 3, 0])


def test_merge_tallies_sums_over_the_batch():
  tallies = jax.vmap(
      lambda c, r: sampler_lib.record_episode(sampler_lib.make_tally(2), c, r, r, jnp.array(True))
  )(jnp.array([0, 1, 1]), jnp.array([0.1, 0.2, 0.3]))
  merged = sampler_lib.merge_tallies(tallies)
  np.testing.assert_allclose(merged.count, [1, 2])
  np.testing.assert_allclose(merged.normalized_return, [0.1, 0.5], atol=1e-6)


def test_bad_config_raises():
  with pytest.raises(ValueError, match="floor"):
    sampler_lib.SamplerConfig(floor=0.0)
  with pytest.raises(ValueError):
    sampler_lib.SamplerConfig(mode="greedy")
  with pytest.raises(ValueError, match="clip_weights"):
    sampler_lib.make_sampler_state(jnp.zeros(3))


# ------------------------------------------------------------------------------------ start-time bins


def test_start_bins_is_checked():
  for bad in (0, 65, 2.0, True):
    with pytest.raises(ValueError, match="start_bins"):
      sampler_lib.SamplerConfig(start_bins=bad)


def test_one_start_bin_keeps_the_state_of_older_checkpoints():
  """With one bin the sampler state and tally have exactly the leaves they had before bins existed."""
  state, tally = sampler_lib.make_sampler_state(jnp.ones(3)), sampler_lib.make_tally(3)
  assert type(state) is sampler_lib.SamplerState and type(tally) is sampler_lib.EpisodeTally
  assert not sampler_lib.has_bins(state) and not sampler_lib.has_bins(tally)
  assert [f.name for f in dataclasses.fields(state)] == ["normalized_return", "mean_reward", "episodes",
                                                         "clip_weights"]
  assert [f.name for f in dataclasses.fields(tally)] == ["normalized_return", "mean_reward", "count"]
  binned = sampler_lib.make_sampler_state(jnp.ones(3), start_bins=5)
  assert sampler_lib.has_bins(binned) and binned.bin_return.shape == (3, 5) and len(jax.tree.leaves(binned)) == 6
  assert sampler_lib.has_bins(sampler_lib.make_tally(3, 5))


def test_start_bin_of_a_time():
  span = jnp.asarray(10.0)
  bins = sampler_lib.start_bin(jnp.asarray([0.0, 2.49, 2.5, 9.99, 10.0, -1e-5]), span, 4)
  np.testing.assert_array_equal(np.asarray(bins), [0, 0, 1, 3, 3, 0])
  np.testing.assert_allclose(sampler_lib.start_span(jnp.asarray(3.0), jnp.asarray(False), 0.1), 2.9)
  np.testing.assert_allclose(sampler_lib.start_span(jnp.asarray(3.0), jnp.asarray(True), 0.1), 3.0)


def test_binned_tally_and_update():
  config = sampler_lib.SamplerConfig(smoothing=0.5, start_bins=3)
  tally = sampler_lib.make_tally(2, 3)
  tally = sampler_lib.record_episode(tally, 1, 0.4, 0.5, jnp.array(True), jnp.asarray(2))
  tally = sampler_lib.record_episode(tally, 1, 0.8, 0.9, jnp.array(True), jnp.asarray(2))
  tally = sampler_lib.record_episode(tally, 1, 0.1, 0.2, jnp.array(True), jnp.asarray(0))
  tally = sampler_lib.record_episode(tally, 0, 0.9, 0.9, jnp.array(False), jnp.asarray(1))  # not finished
  np.testing.assert_array_equal(np.asarray(tally.bin_count), [[0, 0, 0], [1, 0, 2]])
  state = sampler_lib.update_sampler(config, sampler_lib.make_sampler_state(jnp.ones(2), 3), tally)
  np.testing.assert_allclose(np.asarray(state.bin_return), [[0, 0, 0], [0.1, 0, 0.6]], rtol=1e-6)
  np.testing.assert_allclose(np.asarray(state.normalized_return), [0.0, (0.4 + 0.8 + 0.1) / 3], rtol=1e-6)
  # the second batch blends with the smoothing, per bin
  tally2 = sampler_lib.record_episode(sampler_lib.make_tally(2, 3), 1, 1.0, 1.0, jnp.array(True), jnp.asarray(2))
  state = sampler_lib.update_sampler(config, state, tally2)
  np.testing.assert_allclose(np.asarray(state.bin_return)[1], [0.1, 0.0, 0.8], rtol=1e-6)
  np.testing.assert_array_equal(np.asarray(state.bin_episodes)[1], [1, 0, 3])
  with pytest.raises(ValueError, match="bin_id"):
    sampler_lib.record_episode(sampler_lib.make_tally(2, 3), 1, 0.4, 0.5, jnp.array(True))


@pytest.mark.parametrize("mode", ["inverse_return", "uniform"])
def test_start_times_gather_in_the_low_scoring_bin(mode):
  """Bin R̄ [0.9, 0.9, 0.05, 0.9]: inverse return draws bin 2 with p = 20 / (3 / 0.9 + 20) = 0.857; every time
  lies in its bin's quarter of the span; uniform mode ignores the bins' scores."""
  config = sampler_lib.SamplerConfig(mode=mode, start_bins=4)
  state = sampler_lib.make_sampler_state(jnp.ones(2), 4).replace(
      bin_return=jnp.asarray([[0.5] * 4, [0.9, 0.9, 0.05, 0.9]]))
  keys = jax.random.split(jax.random.PRNGKey(0), 20000)
  span = jnp.asarray(8.0)
  times = np.asarray(jax.vmap(lambda k: sampler_lib.sample_start_time(config, state, jnp.asarray(1), span, k))(keys))
  assert times.min() >= 0.0 and times.max() < 8.0
  frac = np.bincount((times // 2.0).astype(int), minlength=4) / len(times)
  expected = [1 / 0.9, 1 / 0.9, 20.0, 1 / 0.9] if mode == "inverse_return" else [1.0] * 4
  np.testing.assert_allclose(frac, np.asarray(expected) / np.sum(expected), atol=0.01)
  inside = times[(times >= 4.0) & (times < 6.0)]  # uniform inside the bin
  assert abs(inside.mean() - 5.0) < 0.02
  # one bin: a plain uniform draw over the span
  plain = sampler_lib.make_sampler_state(jnp.ones(2))
  t1 = np.asarray(jax.vmap(lambda k: sampler_lib.sample_start_time(config, plain, jnp.asarray(1), span, k))(keys))
  assert abs(t1.mean() - 4.0) < 0.05 and t1.min() >= 0.0 and t1.max() < 8.0


def test_a_uniform_share_of_start_times_mixes_the_bins_with_uniform():
  """start_bin_uniform = 0.5 over bin R̄ [0.9, 0.9, 0.05, 0.9]: p_b = 0.5 * the bins' own + 0.5 / 4; 0 gives the
  unmixed draws bit for bit; 1 gives uniform bins; values outside [0, 1] are refused."""
  state = sampler_lib.make_sampler_state(jnp.ones(2), 4).replace(
      bin_return=jnp.asarray([[0.5] * 4, [0.9, 0.9, 0.05, 0.9]]))
  keys = jax.random.split(jax.random.PRNGKey(1), 20000)
  span = jnp.asarray(8.0)

  def draw(**kw):
    config = sampler_lib.SamplerConfig(start_bins=4, **kw)
    return np.asarray(jax.vmap(lambda k: sampler_lib.sample_start_time(config, state, jnp.asarray(1), span, k))(keys))

  own = np.asarray([1 / 0.9, 1 / 0.9, 20.0, 1 / 0.9])
  own = own / own.sum()
  for share in (0.5, 1.0):
    frac = np.bincount((draw(start_bin_uniform=share) // 2.0).astype(int), minlength=4) / len(keys)
    np.testing.assert_allclose(frac, (1 - share) * own + share / 4, atol=0.01)
  np.testing.assert_array_equal(draw(start_bin_uniform=0.0), draw())
  for bad in (-0.1, 1.5, True):
    with pytest.raises(ValueError, match="start_bin_uniform must be a number in"):
      sampler_lib.SamplerConfig(start_bin_uniform=bad)
