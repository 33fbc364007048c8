"""Damaged checkpoints: a resume reports each damaged newer step, moves it aside (never deletes it) and
continues from the newest intact one; readers of a damaged latest step get one clear error."""

from __future__ import annotations

import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.reliability.conftest import expect_error, tally
from vqloco.training import checkpoint as ckpt

CATEGORY = "checkpoints"


def _toy_run(run_dir, steps=(2, 4, 6)):
  """Checkpoints of a toy state at ``steps`` (each a different state)."""
  with ckpt.Checkpointer(run_dir, keep=None) as saver:
    for step in steps:
      state = {"w": jnp.arange(4.0) * step, "key": jax.random.key(step), "iteration": jnp.int32(step),
               "big": jnp.linspace(0.0, 1.0, 4096) + step}
      saver.save(step, state, config={"every": 2}, extra_json={"iteration": step})
  return state


def _data_files(step_folder):
  return sorted((p for p in (step_folder / "state").rglob("*") if p.is_file() and p.parent.name == "d"),
                key=lambda p: p.stat().st_size)


def _flip_bytes(step_folder):
  biggest = _data_files(step_folder)[-1]
  raw = bytearray(biggest.read_bytes())
  middle = len(raw) // 2
  raw[middle: middle + 16] = bytes(b ^ 0xFF for b in raw[middle: middle + 16])
  biggest.write_bytes(bytes(raw))


def _truncate_data(step_folder):
  biggest = _data_files(step_folder)[-1]
  biggest.write_bytes(biggest.read_bytes()[: biggest.stat().st_size // 2])


def _delete_data(step_folder):
  for path in _data_files(step_folder):
    path.unlink()


def _garbage(relative):
  def damage(step_folder):
    (step_folder / relative).write_text("{garbage")
  return damage


def _remove(relative):
  def damage(step_folder):
    target = step_folder / relative
    shutil.rmtree(target) if target.is_dir() else target.unlink()
  return damage


DAMAGES = [
    ("flipped_bytes", _flip_bytes),
    ("truncated_data", _truncate_data),
    ("deleted_data", _delete_data),
    ("config_garbage", _garbage("config/config.json")),
    ("extra_garbage", _garbage("extra/extra.json")),
    ("layout_garbage", _garbage("layout/layout.json")),
    ("metadata_deleted", _remove("state/_METADATA")),
    ("state_deleted", _remove("state")),
    ("commit_marker_deleted", _remove("commit_success.txt")),
]


@pytest.mark.parametrize("name, damage", DAMAGES, ids=[d[0] for d in DAMAGES])
def test_resume_skips_a_damaged_latest_step_and_says_so(tmp_path, name, damage):
  run = tmp_path / "run"
  _toy_run(run)
  damage(ckpt.step_dir(run, 6))
  target, _ = ckpt.load_checkpoint(run, 4)
  lines = []
  state, step, extra = ckpt.restore_newest_intact(run, jax.tree.map(jnp.zeros_like, target), report=lines.append)
  assert step == 4 and extra == {"iteration": 4}
  for got, want in zip(jax.tree.leaves(state), jax.tree.leaves(target)):
    np.testing.assert_array_equal(np.asarray(jax.random.key_data(got) if got.dtype == jax.random.key(0).dtype else got),
                                  np.asarray(jax.random.key_data(want) if want.dtype == jax.random.key(0).dtype
                                             else want))
  assert len(lines) == 1 and "checkpoint step 6" in lines[0] and "newest intact step 4" in lines[0], lines
  moved = run / ckpt.CORRUPT_DIR / "000000000006"
  assert moved.is_dir() and f"moved it to {moved}" in lines[0]
  assert ckpt.all_steps(run) == [2, 4]
  with ckpt.Checkpointer(run) as saver:  # the run goes on: step 6 can be saved again
    saver.save(6, state, config={"every": 2})
  assert ckpt.latest_step(run) == 6
  tally(CATEGORY, "reported, newest intact step used")


def test_no_intact_step_is_an_error_that_moves_nothing(tmp_path):
  run = tmp_path / "run"
  state = _toy_run(run, steps=(2, 4))
  for step in (2, 4):
    _flip_bytes(ckpt.step_dir(run, step))
  listing = sorted(p.name for p in ckpt.checkpoints_dir(run).iterdir())
  with pytest.raises(ckpt.CorruptCheckpointError, match=r"no intact checkpoint .*\(step 4: .*checksums: big; step 2: "):
    ckpt.restore_newest_intact(run, state)
  assert sorted(p.name for p in ckpt.checkpoints_dir(run).iterdir()) == listing
  assert not (run / ckpt.CORRUPT_DIR).exists()
  tally(CATEGORY, "clear error")


def test_a_flipped_byte_is_caught_by_the_checksums(tmp_path):
  """Without its CRC-32s a bit flip in uncompressed array data would restore silently wrong numbers."""
  run = tmp_path / "run"
  _toy_run(run, steps=(2,))
  _flip_bytes(ckpt.step_dir(run, 2))
  with pytest.raises(ckpt.CorruptCheckpointError, match=r"(differ from their saved checksums|corrupt or unreadable)"):
    ckpt.load_checkpoint(run)
  tally(CATEGORY, "clear error")


def _latest_folder(run):
  return ckpt.step_dir(run, ckpt.latest_step(run))


READER_DAMAGES = [d for d in DAMAGES if d[0] in ("flipped_bytes", "truncated_data", "deleted_data", "config_garbage",
                                                 "layout_garbage", "metadata_deleted")]


@pytest.mark.parametrize("name, damage", READER_DAMAGES, ids=[d[0] for d in READER_DAMAGES])
def test_reading_a_damaged_run_is_one_clear_error(stage1_run, tmp_path, capsys, name, damage):
  run = tmp_path / "run"
  shutil.copytree(stage1_run, run)
  damage(_latest_folder(run))
  expect_error(["evaluate-imitation", run, "--json", tmp_path / "e.json"], capsys, CATEGORY,
               r"checkpoint .* (is corrupt|is not valid JSON)", absent=tmp_path / "e.json")


def test_checksums_are_recorded_for_every_array(stage1_run):
  layout = json.loads((_latest_folder(stage1_run) / "layout" / "layout.json").read_text())
  state, _ = ckpt.load_checkpoint(stage1_run)
  arrays = [leaf for leaf in jax.tree.leaves(state) if hasattr(leaf, "shape")]
  assert len(layout["crc32"]) == len(arrays) > 100
  tally(CATEGORY, "checksums recorded")
