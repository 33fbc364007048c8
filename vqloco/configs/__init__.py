"""Bundled training configs (TOML). ``--config stage1_cpu`` (a name without a suffix that is not a file)
reads ``vqloco/configs/stage1_cpu.toml``; :func:`resolve_config` does the lookup."""

from __future__ import annotations

from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parent


def bundled_names() -> tuple[str, ...]:
  """Names of the bundled configs (file stems)."""
  return tuple(sorted(p.stem for p in CONFIG_DIR.glob("*.toml")))


def resolve_config(name_or_path: str | Path) -> Path:
  """The file a ``--config`` value means: an existing path, else a bundled config of that name.

  Raises:
    FileNotFoundError: neither a file nor a bundled config name (the message lists the bundled names).
    IsADirectoryError: a folder.
  """
  path = Path(name_or_path)
  if path.is_file():
    return path
  if path.is_dir():
    raise IsADirectoryError(f"config file {path} is a directory; expected a .toml or .json file")
  bundled = CONFIG_DIR / f"{name_or_path}.toml"
  if path.suffix == "" and bundled.is_file():
    return bundled
  raise FileNotFoundError(f"config file not found: {path} (bundled configs: {', '.join(bundled_names())})")
