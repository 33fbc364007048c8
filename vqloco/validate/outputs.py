"""Output files and folders checked before any work, so that a long computation never ends in a failed write.

An output file must not be a directory, must have the expected suffix, must not be one of the command's
inputs (writing it would destroy the input), and its folder must exist or be creatable and be writable (a
probe file is created and removed at once, which also catches read-only mounts and root-owned system
folders). An output folder must not be a file and must be creatable and writable the same way.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterable, Sequence

PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def _nearest_existing(path: Path) -> Path:
  """``path`` or its nearest ancestor that exists."""
  path = Path(os.path.abspath(path))
  while not path.exists() and path != path.parent:
    path = path.parent
  return path


def check_writable_folder(folder: str | os.PathLike, what: str) -> Path:
  """Checks that files can be written in ``folder`` (created later if missing); returns it.

  Raises:
    NotADirectoryError: ``folder`` or one of its ancestors is a file.
    PermissionError: the nearest existing ancestor cannot be written.
  """
  folder = Path(folder)
  base = _nearest_existing(folder)
  if not base.is_dir():
    raise NotADirectoryError(f"{what} {folder}: {base} is a file, so no folder can be made there")
  try:
    with tempfile.TemporaryFile(dir=base):
      pass
  except OSError as err:
    raise PermissionError(f"{what} {folder}: cannot write in {base} ({err.strerror or err})") from err
  return folder


def check_output_file(
    path: str | os.PathLike, what: str, suffixes: Sequence[str] | None = None,
    inputs: Iterable[str | os.PathLike] = (),
) -> Path:
  """Checks that ``path`` can be written as the ``what`` output (module docstring); returns it.

  Args:
    path: the file to be written.
    what: how error messages name it (e.g. ``"--json"``).
    suffixes: accepted suffixes, lower case with the dot (None: any).
    inputs: the command's input files, which ``path`` must not be.

  Raises:
    IsADirectoryError: ``path`` is a folder. ValueError: a wrong suffix, or ``path`` is an input.
    NotADirectoryError / PermissionError: as :func:`check_writable_folder`.
  """
  path = Path(path)
  if path.is_dir():
    example = path / f"out{suffixes[0] if suffixes else ''}"
    raise IsADirectoryError(f"{what} {path} is a directory; expected a file path (e.g. {example})")
  if suffixes and path.suffix.lower() not in suffixes:
    raise ValueError(f"{what} {path}: expected a file name ending in {' or '.join(suffixes)}")
  here = os.path.realpath(path)
  for source in inputs:
    if os.path.realpath(source) == here:
      raise ValueError(f"{what} {path} is also an input of the command; writing it would overwrite that input")
  check_writable_folder(path.parent, what)
  return path


def check_output_folder(path: str | os.PathLike, what: str) -> Path:
  """Checks that ``path`` is (or can be made as) a writable folder; returns it.

  Raises:
    NotADirectoryError: ``path`` is a file (or under one). PermissionError: it cannot be written.
  """
  path = Path(path)
  if path.exists() and not path.is_dir():
    raise NotADirectoryError(f"{what} {path} is a file; expected a folder")
  return check_writable_folder(path, what)


def check_distinct(outputs: dict[str, str | os.PathLike | None]) -> None:
  """Raises ValueError when two of the named outputs are the same file (None entries are skipped)."""
  seen: dict[str, str] = {}
  for what, path in outputs.items():
    if path is None:
      continue
    key = os.path.realpath(path)
    if key in seen:
      raise ValueError(f"{what} and {seen[key]} name the same file {path}; give each its own path")
    seen[key] = what
