"""The gait table: the gait labels of motion frames and the stage-2 height classes that ask for them.

======== ===== ============================== ==================================================
gait     label height class (target, m)    frames labelled so (vqloco.motion.labels)
======== ===== ============================== ==================================================
stand    0     walk_run (0.3)                 slow and not turning
walk     1     walk_run (0.3)                 moving below the run speed
run      2     walk_run (0.3)                 moving at or above the run speed
jump     3     jump (0.5)                     the airborne window around a jump apex
sit      4     sit (0.1)                      low and slow
======== ===== ============================== ==================================================

A *height class* is a commanded root height of stage 2 (vqloco.envs.gait_activation draws its targets from
them, the stick picks one by its height, the demos command the class of the gait they show), and
:data:`HEIGHT_BOUNDARIES` are the root heights between the classes (0.2 m: sitting below; 0.4 m: a jump's
airborne window above). Everything that needs a gait name, a label index, a target height, a height class or a
class boundary reads it from here.
"""

from __future__ import annotations

import dataclasses

GAITS: tuple[str, ...] = ("stand", "walk", "run", "jump", "sit")
STAND, WALK, RUN, JUMP, SIT = (GAITS.index(g) for g in ("stand", "walk", "run", "jump", "sit"))
# Plot colours per gait (GAITS order), shared by every figure.
GAIT_COLORS: tuple[str, ...] = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:orange")


@dataclasses.dataclass(frozen=True)
class HeightClass:
  """One commanded height of stage 2: its name, target root height (m) and the gaits it asks for."""

  name: str
  target_height: float
  gaits: tuple[str, ...]


HEIGHT_CLASSES: tuple[HeightClass, ...] = (
    HeightClass("sit", 0.1, ("sit",)),
    HeightClass("walk_run", 0.3, ("stand", "walk", "run")),
    HeightClass("jump", 0.5, ("jump",)),
)
HEIGHT_CLASS_NAMES: tuple[str, ...] = tuple(c.name for c in HEIGHT_CLASSES)
TARGET_HEIGHTS: tuple[float, ...] = tuple(c.target_height for c in HEIGHT_CLASSES)  # m, ascending
# The target height (m) of the height class that asks for each gait.
GAIT_TARGET_HEIGHT: dict[str, float] = {g: c.target_height for c in HEIGHT_CLASSES for g in c.gaits}
SIT_HEIGHT, WALK_HEIGHT, JUMP_HEIGHT = TARGET_HEIGHTS  # m
# Root heights (m) between the height classes: a pose below the first sits, one above the second is airborne in
# a jump, one between them stands, walks or runs. The automatic labels, the demos' commands, the stick's height
# classes and the gait env's sit rule all split heights here.
HEIGHT_BOUNDARIES: tuple[float, float] = (0.2, 0.4)
SIT_BELOW, JUMP_ABOVE = HEIGHT_BOUNDARIES


def height_class(name: str) -> HeightClass:
  """The height class called ``name``.

  Raises:
    ValueError: no such class (the message lists them).
  """
  for c in HEIGHT_CLASSES:
    if c.name == name:
      return c
  raise ValueError(f"unknown height class {name!r}; the classes are {list(HEIGHT_CLASS_NAMES)}")
