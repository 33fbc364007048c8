"""Code traces of a (tiny) trained stage-1 policy and decoder rollouts under hand-picked codes."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from vqloco import analysis, networks
from vqloco.envs import imitation as imitation_env
from vqloco.envs import observations
from vqloco.training import evaluate

from tests.analysis.tiny_run import tiny_run_dir

CODES = np.repeat([3, 200], 5)  # 5 steps of code 3, then 5 of code 200


@pytest.fixture(scope="module")
def run(tmp_path_factory):
  return analysis.load_analysis_run(tiny_run_dir(tmp_path_factory))


@pytest.fixture(scope="module")
def trace(run):
  return analysis.collect_codes(run)


@pytest.fixture(scope="module")
def code_rollout(run):
  return analysis.rollout_code_sequence(run, CODES)


def test_trace_covers_every_clip_from_its_first_frame(run, trace):
  steps = int(evaluate.clip_steps(run.library, run.control_dt).max())
  assert trace.names == ("walk_straight", "trot_straight")
  assert trace.codes.shape == trace.gaits.shape == trace.valid.shape == (2, steps)
  assert np.all(trace.valid[:, 0])  # the first step always counts
  assert np.all(np.diff(trace.valid.astype(int), axis=1) <= 0)  # valid steps are a prefix (one episode)
  assert trace.codes.min() >= 0 and trace.codes.max() < run.num_codes == 256
  first = np.asarray(run.library.gait)[np.asarray(run.library.start_idx)]
  np.testing.assert_array_equal(trace.gaits[:, 0], first)  # t = 0 is the clip's first frame
  codes, gaits = trace.clip("trot_straight")
  assert codes.size == gaits.size == int(trace.valid[1].sum())
  assert trace.flat()[0].size == int(trace.valid.sum())
  with pytest.raises(ValueError, match="no clip 'gallop'"):
    trace.clip("gallop")


def test_trace_statistics_match_the_evaluator(run, trace):
  # evaluate.make_evaluator counts codes per gait inside its own rollout; the trace must agree exactly.
  evaluator = evaluate.make_evaluator(run.library, run.policy.run.env, run.policy.nets, randomization=False)
  rows = evaluator(run.policy.params, run.policy.normalizer)
  for c, name in enumerate(trace.names):
    codes, gaits = trace.clip(name)
    ours = analysis.summarize_by_gait(analysis.usage_by_gait(codes, gaits, run.num_codes))
    theirs = rows[c]["codebook"]
    assert set(ours) == set(theirs)
    for gait, stats in theirs.items():
      assert ours[gait]["steps"] == stats["steps"] and ours[gait]["codes_used"] == stats["codes_used"]
      assert ours[gait]["perplexity"] == pytest.approx(stats["perplexity"], rel=1e-5)


def test_code_rollout_starts_at_home_and_feeds_the_decoder(run, code_rollout):
  nq = code_rollout.qpos.shape[1]
  assert code_rollout.qpos.shape == (CODES.size + 1, nq)
  assert code_rollout.joint_pos.shape == (CODES.size + 1, 12) and code_rollout.root_pos.shape == (11, 3)
  assert code_rollout.actions.shape == (CODES.size, 12) and code_rollout.fallen.dtype == bool
  np.testing.assert_array_equal(code_rollout.codes, CODES)
  assert np.all(np.isfinite(code_rollout.qpos))
  env = analysis.rollouts._decoder_rollout(run, CODES.size)[0]
  home = env.physics.robot.home_qpos
  np.testing.assert_allclose(code_rollout.qpos[0], home, atol=1e-6)
  assert code_rollout.root_pos[0, 2] == pytest.approx(0.3235, abs=1e-4)  # the home keyframe height
  # Step 0 by hand: proprio = the home state three times, zero previous actions; normalise; decode code 3.
  nets, params = run.policy.nets, run.policy.params
  qvel = jnp.zeros(env.physics.mjx_model.nv)
  state = observations.proprio_from_state(env.physics.robot, jnp.asarray(home), qvel)
  proprio = jnp.concatenate([jnp.tile(state, 3), jnp.zeros(36)])
  _, f, c = nets.observation_sizes
  obs = networks.Observation(proprio, jnp.zeros(f), jnp.zeros(c))
  normalized = nets.normalize(run.policy.normalizer, obs)
  expected, _ = nets.decode(params, normalized.proprio, params["codebook"][CODES[0]])
  np.testing.assert_allclose(code_rollout.actions[0], expected, rtol=1e-5, atol=1e-7)


def test_code_rollout_is_deterministic_and_validates_codes(run, code_rollout):
  again = analysis.rollout_code_sequence(run, CODES)  # compiled program reused
  np.testing.assert_array_equal(again.qpos, code_rollout.qpos)
  with pytest.raises(ValueError, match=r"\[0, 256\)"):
    analysis.rollout_code_sequence(run, np.array([0, 256]))
  with pytest.raises(ValueError, match="non-empty 1-D integer"):
    analysis.rollout_code_sequence(run, np.array([0.5]))


def test_decoder_env_config_copies_the_stage1_action_settings():
  stage1 = dataclasses.replace(imitation_env.default_config(), action_space="delta_q", action_scale=2,
                               action_prior_gain=0.5)  # an int scale counts as the same setting as 2.0
  config = analysis.decoder_env_config(stage1, 40)
  assert (config.action_space.value, config.action_scale, config.pd) == ("delta_q", 2, stage1.pd)
  assert config.action_prior_gain == 0.5
  assert not config.randomization.enabled and not config.termination.early_termination
  assert config.max_episode_steps == 41 and not config.targets.random_initial_heading


def test_figures_of_real_rollouts(trace, code_rollout):
  import matplotlib.pyplot as plt

  codes, gaits = trace.clip("walk_straight")
  fig = analysis.plot_transitions(codes, gaits, trace.control_dt, title="walk_straight")
  assert fig.axes[0].get_title().startswith("walk_straight:")
  plt.close(fig)
  fig = analysis.plot_code_rollout(code_rollout)
  assert len(fig.axes) == 3 and "3 x 5, 200 x 5" in fig.axes[0].get_title()
  plt.close(fig)
  with pytest.raises(ValueError, match="unknown joint"):
    analysis.plot_code_rollout(code_rollout, joints=("tail_joint",))


def test_render_is_optional(code_rollout):
  frames = analysis.render_rollout(code_rollout, width=64, height=48)
  if frames is None:
    pytest.skip("vqloco.render unavailable or no offscreen GL backend here")
  assert frames.shape == (CODES.size + 1, 48, 64, 3) and frames.dtype == np.uint8
  assert frames.std() > 1.0  # not a blank image
  with pytest.raises(ValueError, match="frame size"):  # renderer errors other than "no GL" propagate
    analysis.render_rollout(code_rollout, width=0, height=48)
