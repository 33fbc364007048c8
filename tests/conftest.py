"""Session-wide fixtures: compiled models are shared so JAX compiles each program once per run."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import vqloco  # noqa: F401  (sets XLA flags and the persistent compilation cache before JAX starts)
from vqloco import paths


@pytest.fixture(scope="session")
def robot():
  """The robot's ids and constants (vqloco.robot.RobotModel) on the flat-ground scene."""
  from vqloco import robot as robot_lib

  return robot_lib.make_robot()


@pytest.fixture(scope="session")
def physics():
  """The MJX physics (vqloco.envs.Physics) with the default PD configuration."""
  from vqloco import envs

  return envs.make_physics()


@pytest.fixture(scope="session")
def shared_data() -> Path:
  """The shared motion data folder; skips the test with a clear reason when it is absent."""
  folder = paths.shared_data_dir()
  if folder is None:
    pytest.skip(
        f"shared motion data not found: set ${paths.DATA_ENV_VAR} or place it at ../shared/data"
    )
  return folder
