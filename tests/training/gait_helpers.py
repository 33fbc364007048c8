"""Shared, lazily built stage-2 test runs (one tiny stage-1 run, its demos, two tiny gait runs) so the gait
tests of tests/training and tests/commands compile each program once per pytest process."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path

from vqloco import cli, training
from vqloco.training import demo_pairs as demos, gait, gait_config, imitation

# The same tiny stage-1 setup as tests/training/test_imitation_training.py (shared compilation cache).
STAGE1_CLIPS = "builtin:stand,walk_straight"
STAGE1_TINY = ["num_envs=2", "unroll_length=4", "num_minibatches=1", "update_epochs=1", "checkpoint_every=2",
               "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"]
GAIT_TINY = ["num_envs=4", "unroll_length=4", "ppo.num_minibatches=2", "ppo.update_epochs=1",
             "amp.num_minibatches=2", "encoder_hidden=16", "value_hidden=16", "amp.hidden=16",
             "checkpoint_every=2"]
GAIT_ITERATIONS = 4
DEMO_SECONDS = 1.0


@functools.lru_cache(maxsize=None)
def root() -> Path:
  path = Path(tempfile.mkdtemp(prefix="vqloco_gait_tests_"))
  atexit.register(shutil.rmtree, path, True)
  return path


@functools.lru_cache(maxsize=None)
def stage1_run() -> Path:
  run = root() / "stage1"
  config = training.TrainConfig().with_overrides(STAGE1_TINY)
  imitation.train_imitation(config, clips=STAGE1_CLIPS, run_dir=run, iterations=2, progress=False, eval_every=0)
  return run


@functools.lru_cache(maxsize=None)
def demos_file() -> Path:
  return Path(demos.record_demos(stage1_run(), root() / "demos.npz", seconds_per_clip=DEMO_SECONDS)["path"])


def gait_config_tiny() -> gait_config.GaitTrainConfig:
  return gait_config.GaitTrainConfig().with_overrides(GAIT_TINY)


@functools.lru_cache(maxsize=None)
def gait_runs() -> tuple[Path, Path, dict, dict]:
  """Run A: 4 iterations uninterrupted (CLI). Run B: 2 iterations, then resumed to 4 (API)."""
  a, b = root() / "gait_a", root() / "gait_b"
  argv = ["train-gait", "--stage1", str(stage1_run()), "--demos", str(demos_file()), "--out", str(a),
          "--iterations", str(GAIT_ITERATIONS)] + sum((["--set", s] for s in GAIT_TINY), [])
  if cli.main(argv) != 0:
    raise RuntimeError("vqloco train-gait failed")
  config = gait_config_tiny()
  first = gait.train_gait_activation(config, stage1_run(), demos=demos_file(), run_dir=b, iterations=2,
                                     progress=False)
  resumed = gait.train_gait_activation(config, stage1_run(), demos=demos_file(), run_dir=b,
                                       iterations=GAIT_ITERATIONS, resume=True, progress=False)
  return a, b, first, resumed
