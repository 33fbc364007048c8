"""A tiny stage-1 run shared by the analysis tests and the notebook test (trained once per pytest session).

pytest's session base folder is the same for every test module, so the first module to ask trains the run
there (16 envs x 8 steps, one iteration, no evaluation: ~2 min on 2 cores) and later modules reuse it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from vqloco.training import TrainConfig, checkpoint
from vqloco.training.imitation import train_imitation

CLIPS = "builtin:walk_straight,trot_straight"
CONFIG = {"ppo": {"num_envs": 16, "unroll_length": 8, "num_minibatches": 2, "update_epochs": 1},
          "checkpoint_every": 1}


def tiny_run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
  """The run directory of a 1-iteration stage-1 run on ``CLIPS`` (default networks: 256 codes)."""
  run_dir = tmp_path_factory.getbasetemp() / "codebook_tiny_run"
  if not run_dir.is_dir() or checkpoint.latest_step(run_dir) is None:
    train_imitation(TrainConfig.from_dict(CONFIG), clips=CLIPS, run_dir=run_dir, iterations=1,
                    resume=True, progress=False, eval_every=0)
  return run_dir
