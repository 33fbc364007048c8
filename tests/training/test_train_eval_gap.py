"""benchmarks/train_eval_gap.py: its rollout, set to the protocol's episodes, reproduces the evaluation
protocol's normalized returns exactly; random starts and the cap score on the same scale."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.training import benchmark_scripts
from tests.training.test_evaluation_protocol import lifted_start
from vqloco.motion import builtin
from vqloco.training import evaluate, policy_io


@pytest.fixture(scope="module")
def setup():
  gap = benchmark_scripts.load("train_eval_gap")
  policy = policy_io.load_policy("pretrained:max")
  physics = policy_io.make_physics(policy.run.env)
  clips = [c for c in builtin.builtin_clips() if c.name in ("stand", "trot_straight")]
  clips.append(lifted_start(clips[0]))  # clip 2: starts in the air, grounded from frame 8 (0.13 s)
  library = policy_io.make_library(clips, physics.robot)
  config = evaluate.protocol_config(policy.run.env)
  env = evaluate.make_eval_env(library, config, True, physics)
  rollout = gap.make_gap_rollout(env, policy.nets, int(env.config.max_episode_steps))  # one compile for both
  return rollout, policy, env


def test_protocol_setting_equals_the_evaluator(setup):
  rollout, policy, env = setup
  horizon = int(env.config.max_episode_steps)
  clip_ids = np.array([0, 0, 1, 1], np.int32)
  key = jax.random.PRNGKey(3)
  ours, finished, _ = rollout(
      policy.params, policy.normalizer, jnp.asarray(clip_ids), jnp.zeros(4), jnp.full(4, float(horizon)), False, key)
  theirs = evaluate.make_rollout(env, policy.nets, horizon)(policy.params, policy.normalizer, jnp.asarray(clip_ids),
                                                            key)
  np.testing.assert_allclose(np.asarray(ours), np.asarray(theirs.normalized_return), rtol=1e-5, atol=1e-6)
  np.testing.assert_array_equal(np.asarray(finished), np.asarray(theirs.success))
  assert np.asarray(ours)[:2].min() > 0.9  # the shipped tracker stands


def test_random_starts_and_the_cap_are_normalized_by_the_steps_possible(setup):
  """A 30-step cap from mid-clip: a standing episode that lives through it scores near 1 (not 30 / T_clip)."""
  rollout, policy, env = setup
  clip_ids = jnp.asarray([0, 0, 0, 0], jnp.int32)
  nr, finished, length = rollout(
      policy.params, policy.normalizer, clip_ids, jnp.asarray([1.0, 3.0, 1.0, 3.0]), jnp.full(4, 30.0), False,
      jax.random.PRNGKey(0))
  np.testing.assert_array_equal(np.asarray(length), [30, 30, 30, 30])
  assert np.all(np.asarray(finished)) and np.asarray(nr).min() > 0.9 and np.asarray(nr).max() <= 1.0 + 1e-6


def test_the_protocol_starts_a_clip_that_begins_in_the_air_at_its_first_grounded_frame(setup):
  """The evaluator's episode of the lifted stand starts at the reference's first grounded frame (its first
  reference root height is that frame's) and lasts the steps from there to the clip's end; the tracker stands
  it through."""
  _, policy, env = setup
  evaluator = evaluate.make_evaluator(env.library, policy.run.env, policy.nets, randomization=False,
                                      physics=env.physics)
  start = float(evaluate.clip_start_times(env.library)[2])
  assert start > 0.1
  result = jax.device_get(evaluator.rollout(policy.params, policy.normalizer, jnp.asarray([0, 2], jnp.int32),
                                            jax.random.PRNGKey(0)))
  lib = env.library
  frame = int(lib.start_idx[2]) + int(round(start * float(lib.fps[2])))
  np.testing.assert_allclose(result.ref_root_height[1, 0], float(lib.root_pos[frame, 2]), atol=1e-5)
  np.testing.assert_allclose(result.ref_root_height[0, 0], float(lib.root_pos[int(lib.start_idx[0]), 2]),
                             atol=1e-5)
  steps = int(np.floor((float(lib.duration[2]) - start) / env.dt + 1e-4))
  assert bool(result.success[1]) and int(result.length[1]) == steps
  assert int(result.length[0]) == int(evaluate.clip_steps(lib, env.dt)[0]) > steps
  rows = evaluator(policy.params, policy.normalizer)
  assert rows[2]["start_s"] == pytest.approx(start) and rows[0]["start_s"] == 0.0


def test_the_protocol_scores_every_run_on_the_papers_reward(setup):
  """A run that trained on a broader pose kernel is evaluated on the paper's reward (its own reward without
  the protocol), with the protocol's randomization whatever it trained with."""
  _, policy, env = setup
  trained = dataclasses.replace(
      policy.run.env, reward=dataclasses.replace(policy.run.env.reward, coef_pose=1.0, scale_pose=0.4),
      randomization=dataclasses.replace(policy.run.env.randomization, friction_range=(1.0, 1.2)))
  protocol = evaluate.make_evaluator(env.library, trained, policy.nets, randomization=True, physics=env.physics)
  assert protocol.env.config.reward == evaluate.PROTOCOL_REWARD
  assert protocol.env.config.reward.coef_pose == 5.0 and protocol.env.config.randomization.friction_range == (0.9, 2.0)
  own = evaluate.make_evaluator(env.library, trained, policy.nets, randomization=True, physics=env.physics,
                                protocol=False)
  assert own.env.config.reward.coef_pose == 1.0 and own.env.config.randomization.friction_range == (1.0, 1.2)
