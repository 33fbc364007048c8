"""Assets are found from the checkout and ship inside the wheel."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

from vqloco import paths

REPO = Path(__file__).resolve().parent.parent


def test_assets_found_from_checkout():
  folder = paths.assets_dir()
  assert (folder / "quadruped.xml").is_file() and (folder / "scene.xml").is_file()


def test_assets_env_override(tmp_path, monkeypatch):
  monkeypatch.setenv("VQLOCO_ASSETS", str(tmp_path))
  assert paths.assets_dir() != tmp_path  # no quadruped.xml there: falls through to the real assets
  (tmp_path / "quadruped.xml").write_text("<mujoco/>")
  assert paths.assets_dir() == tmp_path


def test_wheel_contains_assets(tmp_path):
  result = subprocess.run(
      [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(REPO)],
      capture_output=True, text=True, timeout=300,
  )
  assert result.returncode == 0, result.stderr[-2000:]
  wheel = next(tmp_path.glob("vqloco-*.whl"))
  names = zipfile.ZipFile(wheel).namelist()
  assert "vqloco/assets/quadruped.xml" in names and "vqloco/assets/scene.xml" in names
