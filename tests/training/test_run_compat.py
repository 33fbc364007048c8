"""Runs saved by the code before the robot-spec refactor (run config format 1) keep loading and resuming,
and so do the format-2 runs after it: the committed long-run snapshot (benchmarks/long_run/state, a whole
orbax TrainState; format 2 since the run was branched onto a new recipe) and the shipped policy-only stage 1
(pretrained:max, format 1)."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from vqloco import paths
from vqloco import robot as robot_lib
from vqloco.training import checkpoint, imitation, imitation_ppo, policy_io

REPO = Path(__file__).resolve().parents[2]
SNAPSHOT = REPO / "benchmarks" / "long_run" / "state"


def _needs(path: Path) -> Path:
  if not (path / "config.json").is_file():
    pytest.skip(f"no run directory at {path}")
  return path


@pytest.mark.parametrize("run_dir", [SNAPSHOT, "pretrained:max"])
def test_saved_runs_load_as_policies(run_dir):
  run_dir = _needs(SNAPSHOT) if run_dir == SNAPSHOT else run_dir
  saved = checkpoint.read_run_config(paths.resolve_run_dir(run_dir))
  if saved["format"] == 1:  # the action space sat in the training config; no robot key
    assert saved["train"]["action_space"] == "delta_qdot" and "robot" not in saved["env"]
  else:
    assert saved["format"] == policy_io.RUN_FORMAT and saved["env"]["robot"] == "max"
  policy = policy_io.load_policy(run_dir)
  assert policy.run.env.robot == "max" and policy.run.env.action_space is robot_lib.ActionSpace.DELTA_QDOT
  p, f, c = policy.nets.observation_sizes
  assert (p, f, c, policy.nets.action_size) == (126, 84, 257, 12)
  action, code = policy.act({"state": np.zeros((2, p + f), np.float32), "privileged_state": np.zeros((2, c))})
  assert action.shape == (2, 12) and np.all(np.isfinite(np.asarray(action))) and code.shape == (2,)


def test_the_long_run_snapshot_restores_as_a_typed_train_state_and_would_resume():
  """The whole TrainState of the snapshot restores into the refactored code's structure, and the config a
  ``--resume`` rebuilds from the saved one equals it (no key differs after the format upgrade)."""
  run_dir = _needs(SNAPSHOT)
  step = checkpoint.latest_step(run_dir)
  state = policy_io.load_training_state(run_dir)
  assert isinstance(state, imitation_ppo.TrainState) and int(state.iteration) == step
  num_envs = json.loads((run_dir / "config.json").read_text())["train"]["ppo"]["num_envs"]
  assert state.env_state.obs["state"].shape == (num_envs, 210)
  untyped, _ = checkpoint.load_checkpoint(run_dir)
  np.testing.assert_array_equal(np.asarray(state.learner.params["codebook"]),
                                np.asarray(untyped["learner"]["params"]["codebook"]))
  run = policy_io.load_run_config(run_dir)
  _, rebuilt = imitation.make_run(run.train, run.env, policy_io.read_run_clips(run_dir), run.clip_sources)
  saved = json.loads((run_dir / "config.json").read_text())
  assert checkpoint.config_differences(policy_io.upgrade_run_config(saved), rebuilt.to_dict(),
                                       imitation.RUN_CONFIG_DEFAULTS) == []
  assert rebuilt.to_dict()["format"] == policy_io.RUN_FORMAT == 2
  leaves = jax.tree.leaves(state)
  assert len(leaves) > 150 and all(np.all(np.isfinite(np.asarray(x))) for x in leaves
                                   if np.issubdtype(np.asarray(x).dtype, np.floating))
