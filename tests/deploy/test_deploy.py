"""The exported-policy runtime without training: NumPy rotations, observations and PD targets against the
training code, the layout against the envs, and the forward pass of paper-size networks: JAX, NumPy and ONNX
Runtime agree on 1,000 random observations."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vqloco  # noqa: F401
from vqloco import networks
from vqloco import robot as robot_lib
from vqloco.deploy import OnnxPolicy, forward, frames, layout, observe
from vqloco.deploy import spec as spec_lib
from vqloco.envs import gait_activation, observations
from vqloco.export import build_onnx_model, export as export_lib, weights as weights_lib
from vqloco.motion import kinematics as kin
from vqloco.networks import context as context_lib
from vqloco.training import gait, policy_io

ROOT = Path(__file__).resolve().parents[2]
RNG = np.random.default_rng(0)


def _quats(n: int) -> np.ndarray:
  q = RNG.normal(size=(n, 4))
  return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_importing_vqloco_deploy_imports_neither_jax_nor_mujoco():
  code = ("import sys, vqloco.deploy\n"
          "print(sorted(m for m in ('jax', 'jaxlib', 'mujoco', 'flax', 'brax') if m in sys.modules))")
  proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
  assert proc.returncode == 0, proc.stderr[-2000:]
  assert proc.stdout.strip() == "[]"


def test_numpy_rotations_match_the_jax_kinematics():
  q, v = _quats(64), RNG.normal(size=(64, 3))
  pairs = [(frames.quat_rotate_inverse(q, v), kin.quat_rotate_inverse(q, v)),
           (frames.quat_multiply(q, q[::-1]), kin.quat_multiply(q, q[::-1])),
           (frames.quat_to_matrix(q), kin.quat_to_matrix(q)), (frames.yaw_of_quat(q), kin.yaw_of_quat(q)),
           (frames.heading_quat(q), kin.heading_quat(q)), (frames.gravity_in_body(q), kin.gravity_in_body(q)),
           (frames.vector_to_heading_frame(v, q), kin.vector_to_heading_frame(v, q)),
           (frames.rotation_6d(q), observations.rotation_6d(q))]
  for got, want in pairs:
    np.testing.assert_allclose(got, np.asarray(want), atol=1e-6)


def test_layout_is_the_training_envs():
  env_layout = observations.ObservationLayout(layout.NUM_JOINTS, len(observations.FUTURE_OFFSETS_S))
  assert layout.PROPRIO_SIZE == env_layout.proprio_size == 126
  assert layout.PROPRIO_STATE_SIZE == env_layout.proprio_state_size
  assert layout.FUTURE_TARGET_SIZE == env_layout.future_target_size and layout.CONTEXT_SIZE == gait_activation.CONTEXT_SIZE
  s1, s2 = layout.stage1_layout(observations.FUTURE_OFFSETS_S), layout.stage2_layout()
  layout.check_contiguous(s1, env_layout.policy_size, "stage 1")
  layout.check_contiguous(s2, layout.PROPRIO_SIZE + gait_activation.CONTEXT_SIZE, "stage 2")
  names = [s.name for s in s1]
  assert len(set(names)) == len(names) and names[0] == "proprio[t-2].q" and names[8] == "proprio[t].q"
  assert names[12] == "action[t-3]" and names[-1] == "future[1s].rotation_6d"
  assert s2[-1].name == "context.target_height" and (s2[-1].start, s2[-1].units) == (131, "m")


def test_observations_match_the_envs():
  n = 32
  q, qd, quat, w = RNG.normal(size=(n, 12)), RNG.normal(size=(n, 12)), _quats(n), RNG.normal(size=(n, 3))
  np.testing.assert_allclose(observe.proprio_state(q, qd, quat, w),
                             observations.compute_proprio_state(q, qd, quat, w), atol=1e-6)
  ref_q, ref_pos, ref_quat = RNG.normal(size=(n, 4, 12)), RNG.normal(size=(n, 4, 3)), _quats(n * 4).reshape(n, 4, 4)
  pos = RNG.normal(size=(n, 3))
  got = observe.future_targets(ref_q, ref_pos, ref_quat, pos, quat)

  def env_future(rq, rp, rquat, p, qq):
    ref = observations.ReferenceState(root_pos=rp, root_quat=rquat, joint_pos=rq, joint_vel=rq,
                                      root_lin_vel=rp, root_ang_vel=rp, foot_pos=None, gait=None)
    return observations.compute_future_target(ref, p, qq).reshape(-1)

  want = jax.vmap(env_future)(ref_q, ref_pos, ref_quat, pos, quat)
  np.testing.assert_allclose(got, np.asarray(want), atol=2e-6)
  vel, height, direction, speed, target = RNG.normal(size=(n, 3)), RNG.uniform(0.1, 0.5, n), \
      RNG.uniform(0, 6.3, n), RNG.uniform(0, 3, n), RNG.uniform(0.1, 0.5, n)
  targets = gait_activation.Targets(direction=direction, speed=speed, height=target, steps_left=None, external=None)
  want = jax.vmap(lambda a, b, c, t: gait_activation.compute_context(a, b, c, t))(quat, vel, height, targets)
  np.testing.assert_allclose(observe.compute_context(quat, vel, height, direction, speed, target), want, atol=2e-6)


@pytest.mark.parametrize("space", ["delta_qdot", "delta_q", "absolute"])
def test_pd_targets_match_the_robot(space):
  q, qd, a = RNG.normal(size=(8, 12)), RNG.normal(size=(8, 12)), RNG.normal(size=(8, 12))
  home = robot_lib.make_robot().home_joint_angles
  spec = {"space": space, "scale": 10.0, "prior_gain": 0.5, "home_joint_angles": home.tolist()}
  got = observe.compute_pd_targets(spec, a, q, qd, 1 / 30)
  want = robot_lib.compute_pd_targets(space, 10.0 * a, q, qd, 1 / 30, prior_gain=0.5, home_q=jnp.asarray(home))
  for x, y in zip(got, want):
    np.testing.assert_allclose(x, np.asarray(y), rtol=1e-5, atol=1e-5)


# ---------------------------------------------------------------------------------- forward passes


def _random_normalizer(template, key):
  """Running statistics with random means and stds (0.1-3) in every field."""
  leaves, tree = jax.tree_util.tree_flatten(template.mean)
  keys = jax.random.split(key, 2 * len(leaves))
  mean = [jax.random.normal(k, x.shape) for k, x in zip(keys[::2], leaves)]
  std = [jax.random.uniform(k, x.shape, minval=0.1, maxval=3.0) for k, x in zip(keys[1::2], leaves)]
  return template.replace(mean=jax.tree_util.tree_unflatten(tree, mean),
                          std=jax.tree_util.tree_unflatten(tree, std))


@pytest.fixture(scope="module")
def paper_policies():
  """A paper-size stage-1 policy (encoder 2x256, K = 256 codes of 32, decoder 2x256) with random weights and
  normaliser, and a stage-2 policy (context encoder 2x256) over it."""
  from brax.training.acme import running_statistics

  nets = networks.make_vq_policy_networks(126, 84, 257, 12, decoder_output_scale=1.0, codebook_init_scale=1.0)
  params = nets.init(jax.random.PRNGKey(1))
  norm1 = _random_normalizer(running_statistics.init_state(
      networks.Observation(jnp.zeros(126), jnp.zeros(84), jnp.zeros(257))), jax.random.PRNGKey(2))
  stage1 = policy_io.LoadedPolicy(run=None, step=0, nets=nets, params=params, normalizer=norm1)
  gait_nets = context_lib.make_context_networks(nets, 6, 179, logits_init_scale=1.0)
  norm2 = _random_normalizer(running_statistics.init_state(
      context_lib.GaitObservation(jnp.zeros(126), jnp.zeros(6), jnp.zeros(179))), jax.random.PRNGKey(3))
  stage2 = gait.LoadedGaitPolicy(run=None, step=0, nets=gait_nets, params=gait_nets.init(jax.random.PRNGKey(4)),
                                 normalizer=norm2, frozen=context_lib.make_frozen_decoder(params, norm1, 126))
  return {1: (export_lib.KIND_STAGE1, stage1, weights_lib.stage1_arrays(stage1), "nearest_code"),
          2: (export_lib.KIND_STAGE2, stage2, weights_lib.stage2_arrays(stage2), "argmax_logits")}


@pytest.mark.parametrize("stage", [1, 2])
def test_jax_numpy_and_onnx_agree_on_1000_random_observations(paper_policies, tmp_path, stage):
  kind, policy, arrays, selection = paper_policies[stage]
  path = tmp_path / "policy.onnx"
  path.write_bytes(build_onnx_model(arrays, selection).SerializeToString())
  obs = arrays["obs_mean"] + arrays["obs_std"] * RNG.standard_normal((1000, arrays["obs_mean"].shape[0]))
  obs = obs.astype(np.float32)
  want_action, want_code = export_lib.jax_forward(kind, policy)(obs)
  assert np.abs(want_action).max() > 0.5 and len(np.unique(want_code)) > 20  # a real test, not zeros
  for fn in (forward.NumpyPolicy(arrays, selection), OnnxPolicy(path, threads=1)):
    action, code = fn(obs)
    assert action.shape == (1000, 12) and action.dtype == np.float32 and code.dtype == np.int64
    np.testing.assert_array_equal(code, want_code)
    np.testing.assert_allclose(action, want_action, atol=1e-5, rtol=0)
  single, _ = forward.NumpyPolicy(arrays, selection)(obs[0])
  assert single.shape == (12,)


def test_forward_rejects_a_wrong_input_size(paper_policies):
  arrays, selection = paper_policies[1][2], paper_policies[1][3]
  with pytest.raises(ValueError, match=r"policy input must be \[B, 210\]"):
    forward.NumpyPolicy(arrays, selection)(np.zeros((2, 132), np.float32))
  with pytest.raises(ValueError, match="policy weights miss the array 'codebook'"):
    forward.NumpyPolicy({k: v for k, v in arrays.items() if k != "codebook"}, selection)


def test_spec_names_the_bad_field(tmp_path):
  with pytest.raises(FileNotFoundError, match="exported policy directory not found"):
    spec_lib.read_spec(tmp_path / "nope")
  (tmp_path / "policy.json").write_text(json.dumps({"format": "other"}))
  with pytest.raises(ValueError, match="field 'format' is 'other'"):
    spec_lib.read_spec(tmp_path)
  (tmp_path / "policy.json").write_text(json.dumps({"format": spec_lib.SPEC_FORMAT, "version": 1, "stage": 1}))
  with pytest.raises(ValueError, match=r"missing field\(s\) \['onnx'"):
    spec_lib.read_spec(tmp_path)
