"""Where vqloco finds its robot assets and the shared motion data.

Assets live in the repository's top-level ``assets/`` folder; a wheel installs the same files as the
``vqloco.assets`` package. ``$VQLOCO_ASSETS`` overrides both.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

ROBOT_XML = "quadruped.xml"
SCENE_XML = "scene.xml"
DATA_ENV_VAR = "VQLOCO_DATA"


def assets_dir() -> Path:
  """Returns the folder holding ``quadruped.xml`` and ``scene.xml``.

  Raises:
    FileNotFoundError: when no candidate folder holds the robot MJCF.
  """
  candidates = []
  if os.environ.get("VQLOCO_ASSETS"):
    candidates.append(Path(os.environ["VQLOCO_ASSETS"]))
  try:
    candidates.append(Path(str(importlib.resources.files("vqloco.assets"))))
  except (ModuleNotFoundError, TypeError):
    pass
  candidates.append(Path(__file__).resolve().parent.parent / "assets")
  for folder in candidates:
    if (folder / ROBOT_XML).is_file():
      return folder
  raise FileNotFoundError(
      f"vqloco assets not found: none of {[str(c) for c in candidates]} holds {ROBOT_XML}"
  )


def scene_xml() -> Path:
  """Path of the flat-ground scene MJCF (robot + floor)."""
  return assets_dir() / SCENE_XML


def robot_xml() -> Path:
  """Path of the robot-only MJCF."""
  return assets_dir() / ROBOT_XML


def shared_data_dir() -> Path | None:
  """The shared motion-data folder (``$VQLOCO_DATA`` or ``../shared/data`` beside the checkout), or None."""
  candidates = []
  if os.environ.get(DATA_ENV_VAR):
    candidates.append(Path(os.environ[DATA_ENV_VAR]))
  repo = Path(__file__).resolve().parent.parent
  candidates += [repo.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"]
  for folder in candidates:
    if folder.is_dir():
      return folder
  return None
