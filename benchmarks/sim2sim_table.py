"""The sim-to-sim gap table of several ``vqloco sim2sim`` JSONs (stage 1): per gait class, native vs MJX
normalized return and the gap, one row per setting, as Markdown.

  python benchmarks/sim2sim_table.py benchmarks/results/sim2sim/max_*.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

GAITS = ("stand", "walk", "run", "jump", "sit")


def setting(meta: dict) -> str:
  """A short label of a run's native settings."""
  n = meta["native"]
  parts = [n["physics"]]
  parts.append(f"{n['latency_s'] * 1000:g} ms latency" if n["latency_s"] else "no latency")
  if n["randomization"]:
    parts.append(f"randomized x{meta['episodes']}")
  if n["obs_noise"]:
    parts.append(f"noise {n['obs_noise']:g}")
  if n["torque_speed_limit"]:
    parts.append("torque-speed limit")
  return ", ".join(parts)


def table(paths: list[Path]) -> str:
  """Markdown rows: setting | per gait class 'native / MJX (gap)' | all clips."""
  lines = ["| native setting (MJX side) | " + " | ".join(GAITS) + " | all clips |",
           "|---|" + "---:|" * (len(GAITS) + 1)]
  for path in paths:
    result = json.loads(path.read_text())
    per_gait, blocks = result["per_gait"], result.get("protocol", {})
    cells = []
    for gait in GAITS:
      g = per_gait.get(gait)
      cells.append("" if g is None or "mjx_normalized_return" not in g else
                   f"{g['native_normalized_return']:.3f} / {g['mjx_normalized_return']:.3f} "
                   f"({g['gap_normalized_return']:+.3f})")
    native, mjx = blocks.get("native", {}), blocks.get("mjx", {})
    total = (f"{native['mean_normalized_return']:.3f} / {mjx['mean_normalized_return']:.3f}"
             if native and mjx else "")
    mjx_side = "randomized" if result["meta"]["native"]["randomization"] else "nominal"
    lines.append(f"| {setting(result['meta'])} ({mjx_side}) | " + " | ".join(cells) + f" | {total} |")
  return "\n".join(lines)


def main(argv=None) -> str:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("json", nargs="+", type=Path)
  text = table(parser.parse_args(argv).json)
  print(text)
  return text


if __name__ == "__main__":
  main()
