"""The hostile-input suite's harness: run a command in-process, check its outcome, tally the cases.

Every case calls :func:`vqloco.cli.main` in this process (no JAX compilation: nearly all cases fail during
validation) and checks the goals of issue 27: no traceback, an exit status and ONE stderr line naming what
was wrong, the case done within :data:`CASE_SECONDS`, and (where a folder is given) no file changed. The
outcomes are tallied per category and printed as a table at the end of the pytest session (and written as JSON to
``$VQLOCO_RELIABILITY_TABLE`` when set, for benchmarks/RESULTS.md).
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import json
import os
import re
import time
import warnings
from pathlib import Path

import pytest

from vqloco import cli, paths

CASE_SECONDS = 30.0
TABLE_ENV_VAR = "VQLOCO_RELIABILITY_TABLE"
_TALLY: dict[tuple[str, str], int] = collections.Counter()


@dataclasses.dataclass(frozen=True)
class Outcome:
  """What one in-process command run gave: exit status, stdout, stderr lines, seconds."""

  rc: int
  out: str
  err_lines: list[str]
  seconds: float


def tally(category: str, outcome: str) -> None:
  """Counts one case of ``category`` with ``outcome`` toward the pytest session's table."""
  _TALLY[(category, outcome)] += 1


def run_cli(argv: list[str], capsys) -> Outcome:
  """Runs ``vqloco argv`` in-process; argparse's exit (usage errors) counts as its status. A RuntimeWarning
  (which a real run prints to stderr, e.g. numpy's overflow) fails the case."""
  capsys.readouterr()
  t0 = time.perf_counter()
  with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", RuntimeWarning)
    try:
      rc = cli.main([str(a) for a in argv])
    except SystemExit as exit_:
      rc = int(exit_.code or 0)
  seconds = time.perf_counter() - t0
  runtime = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
  assert not runtime, f"RuntimeWarning(s) during the command: {runtime}"
  captured = capsys.readouterr()
  return Outcome(rc, captured.out, [ln for ln in captured.err.splitlines() if ln.strip()], seconds)


def snapshot(folder: Path) -> dict[str, str]:
  """{relative path: sha1} of every file under ``folder`` (empty when it does not exist)."""
  if not folder.exists():
    return {}
  files = sorted(p for p in folder.rglob("*") if p.is_file())
  return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest() for p in files}


def expect_error(argv: list[str], capsys, category: str, match: str, *, rc: int = 2,
                 unchanged: Path | None = None, absent: Path | None = None) -> Outcome:
  """Runs a case that must fail cleanly: status ``rc``, one stderr line matching ``match`` (regex), no
  traceback, within :data:`CASE_SECONDS`; ``unchanged``: a folder no file of which may change; ``absent``: a
  path that must not be created."""
  before = snapshot(unchanged) if unchanged is not None else None
  got = run_cli(argv, capsys)
  text = "\n".join(got.err_lines)
  assert "Traceback" not in text + got.out, text
  assert got.rc == rc, f"exit {got.rc}, expected {rc}; stderr: {text}; stdout: {got.out[-500:]}"
  assert len(got.err_lines) == 1, f"expected one stderr line, got {len(got.err_lines)}: {text}"
  assert re.search(match, got.err_lines[0]), f"{match!r} not in: {got.err_lines[0]}"
  assert got.err_lines[0].startswith("vqloco"), got.err_lines[0]
  assert got.seconds < CASE_SECONDS, f"took {got.seconds:.1f} s"
  if unchanged is not None:
    assert snapshot(unchanged) == before, f"files under {unchanged} changed"
  if absent is not None:
    assert not absent.exists(), f"{absent} was created"
  tally(category, "clear error" if rc == 2 else f"exit {rc}, one line")
  return got


def expect_success(argv: list[str], capsys, category: str, outcome: str = "accepted") -> Outcome:
  """Runs a case that must succeed (status 0, no traceback, no stderr, within :data:`CASE_SECONDS`)."""
  got = run_cli(argv, capsys)
  text = "\n".join(got.err_lines)
  assert "Traceback" not in text + got.out, text
  assert got.rc == 0, f"exit {got.rc}; stderr: {text}"
  assert got.seconds < CASE_SECONDS, f"took {got.seconds:.1f} s"
  tally(category, outcome)
  return got


@pytest.fixture(scope="session")
def data_root() -> Path:
  """The shared data folder; skips (saying why) when it is absent. The files are only read, never copied
  into the repository: mutations are written to tmp_path."""
  folder = paths.shared_data_dir()
  if folder is None or not (folder / "lifelike_max_motions").is_dir() or not (folder / "dog_mocap").is_dir():
    pytest.skip(f"reliability suite: shared motion data not found (set ${paths.DATA_ENV_VAR} or place it at "
                "../shared/data with lifelike_max_motions/ and dog_mocap/)")
  return folder


@pytest.fixture(scope="session")
def max_clip(data_root) -> Path:
  """A real lifelike Max clip (the shortest, 6.6 s at 120 fps)."""
  return data_root / "lifelike_max_motions" / "dog_quad_walkrun_007_ret.txt"


@pytest.fixture(scope="session")
def keypoint_file(data_root) -> Path:
  """A real dog_mocap keypoint file (the shortest: a trot cycle, 33 frames)."""
  return data_root / "dog_mocap" / "dog_trot_joint_pos.txt"


def pytest_terminal_summary(terminalreporter):
  if not _TALLY:
    return
  rows = sorted(_TALLY.items())
  terminalreporter.write_sep("-", f"reliability cases: {sum(_TALLY.values())}")
  for (category, outcome), count in rows:
    terminalreporter.write_line(f"{category:28s} {outcome:34s} {count:4d}")
  if os.environ.get(TABLE_ENV_VAR):
    table = [{"category": c, "outcome": o, "count": n} for (c, o), n in rows]
    Path(os.environ[TABLE_ENV_VAR]).write_text(json.dumps(table, indent=2) + "\n")


@pytest.fixture(scope="session")
def stage1_run() -> Path:
  """A finished tiny stage-1 run (tests/training/gait_helpers: shared with the gait tests, built once)."""
  from tests.training import gait_helpers

  return gait_helpers.stage1_run()


@pytest.fixture(scope="session")
def demos_file() -> Path:
  """The demos .npz recorded from :func:`stage1_run`."""
  from tests.training import gait_helpers

  return gait_helpers.demos_file()


@pytest.fixture(scope="session")
def stage2_run() -> Path:
  """A finished tiny stage-2 run (4 iterations; gait_helpers.gait_runs' run A)."""
  from tests.training import gait_helpers

  return gait_helpers.gait_runs()[0]
