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
  assert "vqloco/configs/stage1_cpu.toml" in names  # the bundled training configs ship too
  assert "vqloco/configs/stage2_cpu.toml" in names


def test_atomic_writes_keep_the_old_file_on_error(tmp_path):
  import numpy as np

  from vqloco import fileio

  target = tmp_path / "lib.npz"
  fileio.savez_atomic(target, a=np.arange(3))
  before = target.read_bytes()

  class Boom(Exception):
    pass

  class Unsaveable:
    def __array__(self, *args, **kwargs):
      raise Boom("cannot convert")

  try:
    fileio.savez_atomic(target, a=Unsaveable())
  except Boom:
    pass
  assert target.read_bytes() == before  # the old file is intact
  assert [p.name for p in tmp_path.iterdir()] == ["lib.npz"]  # no temporary left behind
  assert fileio.savez_atomic(tmp_path / "noext", b=np.zeros(1)).name == "noext.npz"
