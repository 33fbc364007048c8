"""The second robot through the stage-1 pipeline: the built-in library retargeted to the Go2, its env, clip
files that name their robot, and (slow) ``--robot go2`` from training to evaluation on the CLI."""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from vqloco import cli, robot as robot_lib
from vqloco.envs import imitation as imitation_env
from vqloco.motion import builtin, clip as clip_lib, clip_spec
from vqloco.training import checkpoint, imitation, policy_io

TINY = ["num_envs=2", "unroll_length=4", "num_minibatches=1", "update_epochs=1", "checkpoint_every=2",
        "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"]


@pytest.fixture(scope="module")
def go2():
  return robot_lib.make_robot(spec="go2")


def test_builtin_library_retargets_to_the_go2(go2):
  """The procedural dog, retargeted to the Go2's legs: millimetre foot error, no joint-limit violation."""
  clips = builtin.builtin_clips(robot=go2)
  report = builtin.builtin_report(robot=go2)
  assert len(clips) == 26 and {c.robot for c in clips} == {"go2"}
  assert set(report) == {c.name for c in clips if not c.name.endswith("_mirror")}
  assert max(r["foot_error_mm_mean"] for r in report.values()) < 1.0
  assert sum(r["joint_limit_violations"] for r in report.values()) == 0
  assert min(r["footfall_agreement"] for r in report.values()) > 0.95
  walk = next(c for c in clips if c.name == "walk_straight")
  lo, hi = go2.joint_range[:, 0], go2.joint_range[:, 1]
  assert np.all(walk.joint_pos >= lo - 1e-6) and np.all(walk.joint_pos <= hi + 1e-6)
  # Shorter legs than the Max's: a lower trunk over the same dog motion.
  max_walk = next(c for c in builtin.builtin_clips() if c.name == "walk_straight")
  assert 0.5 < np.median(walk.root_pos[:, 2]) / np.median(max_walk.root_pos[:, 2]) < 0.95


def test_clips_name_their_robot_and_other_robots_refuse_them(go2, tmp_path):
  clips, _ = clip_spec.resolve_clips("builtin:stand", go2)
  path = clip_lib.save_clips(tmp_path / "go2.npz", clips)
  assert clip_lib.read_clips_file(path)[0][0].robot == "go2"
  assert json.loads(str(np.load(path)["metadata"]))["clips"][0]["robot"] == "go2"
  with pytest.raises(ValueError, match=r"clips \['stand \(go2\)'\] are for another robot than 'max'"):
    clip_lib.MotionLibrary.from_clips(clips, robot_lib.make_robot())
  library = clip_lib.MotionLibrary.from_clips(clips, go2)
  with pytest.raises(ValueError, match="the motion library is for robot 'go2', the env config for 'max'"):
    imitation_env.ImitationEnv(library, imitation_env.default_config())


def test_go2_env_reset_has_its_layout_and_limits(go2):
  _, config = imitation.load_configs("stage1_cpu", [], robot="go2")
  assert (config.robot, config.pd.torque_limit, config.randomization.torque_limit_range) == ("go2", 23.7, (21.3, 26.1))
  assert config.action_scale == 10.0 and config.action_prior_gain == 1.0  # the bundled config still applies
  env = policy_io.make_env(clip_spec.resolve_clips("builtin:stand", go2)[0], config)
  state = env.reset(jax.random.PRNGKey(0))
  assert env.observation_size == {"state": (210,), "privileged_state": (257,)} and env.action_size == 12
  tau = np.asarray(state.domain.torque_limit)
  assert np.all((tau[2::3] > 21.3 * 1.9) & (tau[2::3] < 26.1 * 1.92)) and np.all(tau[0::3] <= 26.1)
  q = np.asarray(state.obs["state"][env.layout.proprio_field("joint_pos")])
  np.testing.assert_allclose(q, np.asarray(state.pipeline_state.qpos)[go2.joint_qpos_adr], atol=1e-6)
  with pytest.raises(ValueError, match="config env.robot: expected 'go2'"):
    imitation.load_configs(None, ["env.robot=max"], robot="go2")


@pytest.mark.slow
def test_go2_trains_evaluates_and_resumes_through_the_cli(tmp_path):
  """``train-imitation --robot go2`` on built-in clips, then evaluation, from the run directory alone."""
  run = tmp_path / "run"
  argv = ["train-imitation", "--robot", "go2", "--out", str(run), "--clips", "builtin:stand,walk_straight",
          "--iterations", "2", "--eval-every", "2"] + sum((["--set", s] for s in TINY), [])
  assert cli.main(argv) == 0
  saved = policy_io.load_run_config(run)
  assert saved.env.robot == "go2" and saved.env.pd.torque_limit == 23.7
  assert {c.robot for c in policy_io.read_run_clips(run)} == {"go2"}
  assert cli.main(["train-imitation", "--out", str(run), "--resume", "--iterations", "3"]) == 0
  assert checkpoint.latest_step(run) == 3
  assert cli.main(["evaluate-imitation", str(run), "--json", str(tmp_path / "eval.json"),
                   "--randomization", "off"]) == 0
  result = json.loads((tmp_path / "eval.json").read_text())
  assert result["meta"]["clips"] == ["stand", "walk_straight"] and 0 <= result["mean_normalized_return"] <= 1
  assert cli.main(["demo", "--stand", "--robot", "go2", "--num-envs", "4", "--seconds", "0.5"]) == 0
