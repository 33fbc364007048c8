"""How low and how high the stage-1 tracker's own demos go, per commanded height class: the bound a stage 2
over its frozen decoder starts from (RESULTS.md E37).

Reads a demos file with ``qpos`` (``vqloco record-demos``, 2026-12-24 or later) and prints, per commanded
height class (the demo context's target height: sit / walk_run / jump) and per clip, the root height's
percentiles and the share of pairs below the stage-2 sit goal (0.18 m) and above its jump goal (0.45 m)::

  python benchmarks/demo_heights.py runs/demos_max.npz [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SIT_GOAL_M = 0.18  # issue 23: mean root height under the sit command
JUMP_GOAL_M = 0.45  # issue 23: apex under the jump command


def summarize(heights: np.ndarray) -> dict:
  """Percentiles (5, 50, 95), min, max of root heights [N] m and the shares below / above the goals."""
  p5, p50, p95 = np.percentile(heights, [5, 50, 95])
  return {"pairs": int(heights.size), "min_m": float(heights.min()), "p5_m": float(p5), "median_m": float(p50),
          "p95_m": float(p95), "max_m": float(heights.max()),
          "share_below_sit_goal": float(np.mean(heights < SIT_GOAL_M)),
          "share_above_jump_goal": float(np.mean(heights > JUMP_GOAL_M))}


def demo_heights(path: str | Path) -> dict:
  """``{"by_command": {class: summary}, "by_clip": {clip: {class: summary}}}`` of a demos file.

  Raises:
    ValueError: the file has no ``qpos`` / ``context`` (recorded before they existed).
  """
  sys.path.insert(0, str(REPO))
  from vqloco.motion import gaits  # noqa: PLC0415
  from vqloco.training import demo_pairs, gait  # noqa: PLC0415

  demos = demo_pairs.load_demos(path)
  if demos.qpos is None or demos.context is None:
    raise ValueError(f"demos file {path}: no 'qpos' / 'context' arrays; re-record it with `vqloco record-demos`")
  height = demos.qpos[:, 2]  # the free joint (root position, quaternion) comes first in the robots' qpos
  command = gait.demo_height_classes(demos.context)
  out = {"by_command": {}, "by_clip": {}}
  for k, name in enumerate(gaits.HEIGHT_CLASS_NAMES):
    if np.any(command == k):
      out["by_command"][name] = summarize(height[command == k])
  for c, clip in enumerate(demos.clip_names):
    rows = demos.clip_id == c
    out["by_clip"][clip] = {name: summarize(height[rows & (command == k)])
                            for k, name in enumerate(gaits.HEIGHT_CLASS_NAMES) if np.any(rows & (command == k))}
  return out


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("demos")
  parser.add_argument("--json", default=None)
  args = parser.parse_args(argv)
  out = demo_heights(args.demos)
  print("| commanded | pairs | min | p5 | median | p95 | max | < 0.18 m | > 0.45 m |")
  print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
  for name, s in out["by_command"].items():
    print(f"| {name} | {s['pairs']} | {s['min_m']:.3f} | {s['p5_m']:.3f} | {s['median_m']:.3f} | {s['p95_m']:.3f} | "
          f"{s['max_m']:.3f} | {100 * s['share_below_sit_goal']:.1f} % | {100 * s['share_above_jump_goal']:.1f} % |")
  if args.json:
    Path(args.json).write_text(json.dumps(out, indent=2))
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
