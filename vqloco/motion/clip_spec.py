"""Clip specs: the one parser of what a command or a run means by its clips.

A spec is ``"builtin"`` (the whole built-in library, vqloco.motion.builtin), ``"builtin:PATTERN[,PATTERN...]"``
(built-in clips whose names match an fnmatch pattern, e.g. ``builtin:walk_*,trot_*``), a clip file or folder
(vqloco.motion.formats: Max JSON clips, clip ``.npz``), a :class:`~vqloco.motion.clip.MotionClip`, or a list
mixing them. :func:`resolve_clips` reads them; :func:`clip_sources` names them (what a run records) without
reading anything.
"""

from __future__ import annotations

import fnmatch
from pathlib import Path
from typing import Sequence

from vqloco import robot as robot_lib
from vqloco.motion import builtin as builtin_lib
from vqloco.motion import clip as clip_lib
from vqloco.motion import formats

BUILTIN = "builtin"
ClipsArg = str | Path | clip_lib.MotionClip | Sequence[str | Path | clip_lib.MotionClip]


def is_builtin(item: object) -> bool:
  """Whether ``item`` is the spec ``builtin`` or ``builtin:PATTERN,...``."""
  return isinstance(item, (str, Path)) and (str(item) == BUILTIN or str(item).startswith(BUILTIN + ":"))


def builtin_subset(spec: str, robot: robot_lib.RobotModel | None = None) -> list[clip_lib.MotionClip]:
  """The built-in clips of ``builtin`` or ``builtin:PATTERN,PATTERN`` (fnmatch on clip names), retargeted to
  ``robot`` (default: the Max).

  Raises:
    ValueError: an empty pattern list, or a pattern that matches no built-in clip.
  """
  clips = builtin_lib.builtin_clips(robot=robot)
  if spec == BUILTIN:
    return clips
  patterns = [p.strip() for p in spec.split(":", 1)[1].split(",") if p.strip()]
  if not patterns:
    raise ValueError(f"clips {spec!r}: expected builtin:PATTERN[,PATTERN...]")
  names = [c.name for c in clips]
  chosen = []
  for pattern in patterns:
    hits = [n for n in names if fnmatch.fnmatchcase(n, pattern)]
    if not hits:
      raise ValueError(f"clips {spec!r}: pattern {pattern!r} matches no built-in clip; they are {names}")
    chosen += [n for n in hits if n not in chosen]
  return [c for c in clips if c.name in chosen]


def _items(clips: ClipsArg) -> list:
  return [clips] if isinstance(clips, (str, Path, clip_lib.MotionClip)) else list(clips)


def resolve_clips(
    clips: ClipsArg, robot: robot_lib.RobotModel | None = None, force: bool = False
) -> tuple[list[clip_lib.MotionClip], tuple[str, ...]]:
  """(clips, sources) of a clip spec (module docstring); built-in clips are retargeted to ``robot``. Clips
  read from files are checked for plausibility (vqloco.validate.motion; ``force`` accepts implausible ones).

  Raises:
    FileNotFoundError: a missing file or folder.
    ValueError: an empty selection, a pattern matching nothing, duplicate names, or a bad or implausible file.
  """
  items = _items(clips)
  if not items:
    raise ValueError("clips: expected 'builtin', clip files/folders or MotionClips, got an empty list")
  out = []
  for item in items:
    if isinstance(item, clip_lib.MotionClip):
      out.append(item)
    elif is_builtin(item):
      out += builtin_subset(str(item), robot)
    else:
      out += formats.load_clips([item], force=force)
  names = [c.name for c in out]
  repeated = sorted({n for n in names if names.count(n) > 1})
  if repeated:
    raise ValueError(f"clips: names must be unique, repeated: {repeated}")
  return out, clip_sources(items)


def clip_sources(clips: ClipsArg) -> tuple[str, ...]:
  """The ``sources`` :func:`resolve_clips` records for ``clips``, without reading any clip."""
  return tuple(
      f"clip:{item.name}" if isinstance(item, clip_lib.MotionClip)
      else str(item) if is_builtin(item)
      else str(Path(item).resolve())
      for item in _items(clips)
  )
