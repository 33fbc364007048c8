"""MkDocs hooks: the repository's results pages and figures join the site at their repository paths.

``benchmarks/RESULTS.md`` (the measured numbers, by topic) is the site's results page as it is in the
repository, and every PNG/GIF/JPG under ``benchmarks/results/``, ``benchmarks/long_run/`` and ``experiments/results/`` is published at
the same relative path, so the image links of RESULTS.md and the docs pages (``../benchmarks/results/...``
from a docs page) work both on a code host and in the built site, and ``mkdocs build --strict`` fails on a
broken one.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
PAGES = ("benchmarks/RESULTS.md",)
FIGURE_FOLDERS = ("benchmarks/results", "benchmarks/long_run", "experiments/results")
FIGURE_SUFFIXES = (".png", ".gif", ".jpg", ".svg")


def on_files(files: Files, config, **kwargs) -> Files:
  """Adds the results page and the result figures as virtual files at their repository paths."""
  paths = [ROOT / p for p in PAGES]
  for folder in FIGURE_FOLDERS:
    paths += sorted(p for p in (ROOT / folder).rglob("*") if p.suffix.lower() in FIGURE_SUFFIXES)
  for path in paths:
    files.append(File.generated(config, path.relative_to(ROOT).as_posix(), abs_src_path=str(path)))
  return files
