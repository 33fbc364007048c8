"""Atomic file writes: a crash mid-write never leaves a half-written file under the final name."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

import numpy as np


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
  """Yields a file object on a temporary file beside ``path``; on success it is fsynced and renamed over
  ``path``, on any error it is removed and ``path`` is left as it was."""
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
  try:
    with os.fdopen(fd, mode) as f:
      yield f
      f.flush()
      os.fsync(f.fileno())
    os.replace(tmp, path)
  except BaseException:
    Path(tmp).unlink(missing_ok=True)
    raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
  """Writes ``text`` to ``path`` atomically."""
  with atomic_writer(path, "w") as f:
    f.write(text)


def savez_atomic(path: str | os.PathLike, **arrays: np.ndarray) -> Path:
  """``np.savez(path, **arrays)`` written atomically; like numpy, appends ``.npz`` when missing."""
  path = Path(path)
  if path.suffix != ".npz":
    path = path.with_name(path.name + ".npz")
  with atomic_writer(path, "wb") as f:
    np.savez(f, **arrays)
  return path
