"""Where vqloco finds its robot assets and the shared motion data.

Assets (every registered robot's MJCF and scene, vqloco.robots) live in the repository's top-level
``assets/`` folder; a wheel installs the same files as the ``vqloco.assets`` package. ``$VQLOCO_ASSETS``
overrides both.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

ROBOT_XML = "quadruped.xml"  # the default robot's MJCF: its presence marks an assets folder
SCENE_XML = "scene.xml"
DATA_ENV_VAR = "VQLOCO_DATA"


def assets_dir() -> Path:
  """Returns the folder holding the robots' MJCF files: ``$VQLOCO_ASSETS``, else the ``assets/`` folder of the
  checkout this vqloco was imported from, else the installed ``vqloco.assets`` package (a checkout uses its own
  assets even when another checkout is installed in the environment).

  Raises:
    FileNotFoundError: when no candidate folder holds the robot MJCF.
  """
  candidates = []
  if os.environ.get("VQLOCO_ASSETS"):
    candidates.append(Path(os.environ["VQLOCO_ASSETS"]))
  candidates.append(Path(__file__).resolve().parent.parent / "assets")
  try:
    candidates.append(Path(str(importlib.resources.files("vqloco.assets"))))
  except (ModuleNotFoundError, TypeError):
    pass
  for folder in candidates:
    if (folder / ROBOT_XML).is_file():
      return folder
  raise FileNotFoundError(
      f"vqloco assets not found: none of {[str(c) for c in candidates]} holds {ROBOT_XML}"
  )


def asset(name: str) -> Path:
  """Path of the asset file ``name`` (e.g. a robot spec's ``mjcf`` or ``scene``).

  Raises:
    FileNotFoundError: the assets folder has no such file.
  """
  path = assets_dir() / name
  if not path.is_file():
    raise FileNotFoundError(f"vqloco asset not found: {path}")
  return path


def scene_xml() -> Path:
  """Path of the default robot's flat-ground scene MJCF (robot + floor)."""
  return assets_dir() / SCENE_XML


def robot_xml() -> Path:
  """Path of the default robot's robot-only MJCF."""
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


PRETRAINED_PREFIX = "pretrained:"
PRETRAINED_STAGES = ("stage1", "stage2")


def pretrained_root() -> Path:
  """The folder of the shipped pretrained skills (``vqloco/pretrained/<name>/<stage>/``)."""
  return Path(__file__).resolve().parent / "pretrained"


def pretrained_export_dir(name: str, stage: int) -> Path:
  """The folder of skill set ``name``'s shipped export of its stage-``stage`` policy
  (``vqloco/pretrained/<name>/export_stage<stage>``, what ``vqloco play pretrained:<name>`` runs)."""
  return pretrained_root() / name / f"export_stage{stage}"


def pretrained_names() -> list[str]:
  """Names of the shipped pretrained skill sets (folders holding at least a stage-1 policy)."""
  root = pretrained_root()
  return sorted(p.name for p in root.iterdir() if (p / "stage1" / "config.json").is_file()) if root.is_dir() else []


def resolve_run_dir(run_dir: str | os.PathLike, stage: str = "stage1") -> Path:
  """The folder a run argument names: ``pretrained:NAME`` is the shipped ``stage`` run of skill set NAME
  (``vqloco/pretrained/NAME/stage1`` or ``stage2``); anything else is a path, returned as given.

  Raises:
    FileNotFoundError: an unknown pretrained name, or a skill set without that stage.
    ValueError: ``stage`` is not one of :data:`PRETRAINED_STAGES`.
  """
  if stage not in PRETRAINED_STAGES:
    raise ValueError(f"pretrained stage: expected one of {PRETRAINED_STAGES}, got {stage!r}")
  text = os.fspath(run_dir)
  if not text.startswith(PRETRAINED_PREFIX):
    return Path(text)
  name = text[len(PRETRAINED_PREFIX):]
  folder = pretrained_root() / name / stage
  if not (folder / "config.json").is_file():
    names = pretrained_names()
    if name in names:
      raise FileNotFoundError(f"{text}: the shipped skill set {name!r} has no {stage} policy "
                              f"(expected {folder / 'config.json'})")
    raise FileNotFoundError(f"{text}: no such pretrained skill set; shipped: {names or 'none'}")
  return folder
