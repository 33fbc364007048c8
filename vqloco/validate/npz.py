"""Reading ``.npz`` / ``.npy`` files so that an empty, truncated or foreign file is one clear ValueError.

``np.load`` lets ``EOFError``, ``zipfile.BadZipFile``, ``zlib.error``, ``OSError`` or a pickle complaint
escape, depending on how the file is damaged; :func:`read_npz` and :func:`read_npy` turn each into a
ValueError naming the file and what was expected. Arrays are read eagerly (a truncated member fails here,
not later in the caller).
"""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

_ZIP_MAGIC, _NPY_MAGIC = b"PK", b"\x93NUMPY"
_READ_ERRORS = (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, KeyError, NotImplementedError)


def _existing_file(path: str | os.PathLike, what: str) -> Path:
  path = Path(path)
  if path.is_dir():
    raise IsADirectoryError(f"{what} {path} is a directory, expected a file")
  if not path.is_file():
    raise FileNotFoundError(f"{what} not found: {path}")
  if path.stat().st_size == 0:
    raise ValueError(f"{what} {path} is empty (0 bytes)")
  return path


def read_npz(path: str | os.PathLike, what: str = "npz file") -> dict[str, np.ndarray]:
  """All arrays of the ``.npz`` at ``path`` (no pickles), read eagerly.

  Raises:
    FileNotFoundError: no such file. IsADirectoryError: ``path`` is a folder.
    ValueError: an empty, truncated or corrupt file, a file that is not an ``.npz`` archive (e.g. a plain
      ``.npy``), or one holding pickled objects; the message names ``what`` and the file.
  """
  path = _existing_file(path, what)
  magic = _magic(path)
  if magic.startswith(_NPY_MAGIC):
    raise ValueError(f"{what} {path}: not a readable .npz archive (it holds a single .npy array)")
  if not magic.startswith(_ZIP_MAGIC):
    raise ValueError(f"{what} {path}: not a readable .npz archive (no zip signature; {_kind(magic)})")
  try:
    data = np.load(path, allow_pickle=False)
    with data:
      return {key: np.asarray(data[key]) for key in data.files}
  except _READ_ERRORS as err:
    if str(err).startswith(f"{what} {path}:"):
      raise
    raise ValueError(f"{what} {path}: not a readable .npz of arrays ({_describe(err)})") from err


def read_npy(path: str | os.PathLike, what: str = "npy file") -> np.ndarray:
  """The array of the ``.npy`` at ``path`` (no pickles).

  Raises:
    FileNotFoundError: as :func:`read_npz`.
    IsADirectoryError: as :func:`read_npz`.
    ValueError: as :func:`read_npz`.
  """
  path = _existing_file(path, what)
  magic = _magic(path)
  if not magic.startswith(_NPY_MAGIC):
    what_it_is = "an .npz archive" if magic.startswith(_ZIP_MAGIC) else _kind(magic)
    raise ValueError(f"{what} {path}: not a .npy array file ({what_it_is})")
  try:
    data = np.load(path, allow_pickle=False)
  except _READ_ERRORS as err:
    raise ValueError(f"{what} {path}: not a readable .npy array ({_describe(err)})") from err
  return data


def _magic(path: Path) -> bytes:
  with open(path, "rb") as f:
    return f.read(8)


def _kind(magic: bytes) -> str:
  """A guess at what a file starting with ``magic`` is, for error messages."""
  try:
    magic.decode("ascii")
  except UnicodeDecodeError:
    return "a binary file of another kind"
  return "it looks like a text file"


def _describe(err: BaseException) -> str:
  text = str(err).strip().splitlines()
  first = text[0] if text else ""
  if "allow_pickle" in first or "pickle" in first.lower():
    return "it holds pickled Python objects, which vqloco never reads"
  if isinstance(err, zipfile.BadZipFile) and "not a zip file" in first:
    return "truncated or damaged: the zip directory at its end is missing"
  if isinstance(err, (EOFError, zlib.error)) or "truncated" in first.lower() or "end of" in first.lower():
    return f"truncated or damaged: {type(err).__name__}: {first}"
  return f"{type(err).__name__}: {first}" if first else type(err).__name__
