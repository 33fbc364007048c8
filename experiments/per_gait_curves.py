"""Paper Fig. 3: imitation return per gait against training wall-clock hours (one run, all gaits).

Trains the main run (all built-in clips, the paper's settings) in ``eval_points`` segments; after each the
deterministic policy plays every clip from its start (randomization off) and the per-step normalized
imitation reward r_t / r_max is averaged per *reference gait label of the frame* (a fallen episode's
remaining steps score 0), so a jump clip's run-up counts as walk or run and only its flights as jump.

    python experiments/per_gait_curves.py --budget small --out out/per_gait

Writes ``per_gait_curves.png``, ``per_gait_curves.csv`` (one row per evaluation) and ``results.json``
(``final`` and ``mean`` return per gait: the last point and the mean over the points).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments import common  # noqa: E402
from vqloco.motion.clip import GAITS  # noqa: E402

STUDY = "per_gait_curves"


def curve_summary(rows: Sequence[dict[str, float]]) -> dict[str, Any]:
  """``{"final": {gait: last return}, "mean": {gait: mean over points}, "points": n}`` (gaits with data)."""
  out: dict[str, Any] = {"final": {}, "mean": {}, "points": len(rows)}
  for gait in GAITS:
    values = [r[f"return_{gait}"] for r in rows if not math.isnan(r.get(f"return_{gait}", math.nan))]
    if values:
      out["final"][gait] = values[-1]
      out["mean"][gait] = sum(values) / len(values)
  return out


def plot_curves(rows: Sequence[dict[str, float]], path: Path) -> Path:
  """One line per gait: return against wall-clock hours."""
  fig, ax = common.figure_axes()
  hours = [r["walltime_h"] for r in rows]
  for gait in GAITS:
    values = [r[f"return_{gait}"] for r in rows]
    if all(math.isnan(v) for v in values):
      continue
    ax.plot(hours, values, "o-", color=common.GAIT_COLORS[gait], label=gait)
  ax.set_xlabel("training wall-clock time (h)")
  ax.set_ylabel("normalized imitation return")
  ax.set_ylim(0.0, 1.0)
  ax.legend(loc="lower right")
  ax.set_title("Imitation performance per gait (cf. paper Fig. 3)")
  return common.save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the study (see module docstring); returns the results dict."""
  args = common.make_parser(__doc__.splitlines()[0]).parse_args(argv)
  budget, out = common.budget_of(args.budget), common.output_dir(args)
  run_dir = common.ensure_main_run(budget, common.runs_dir(args))
  rows = common.read_gait_curve(run_dir)
  common.write_csv(out / f"{STUDY}.csv", rows)
  figure = plot_curves(rows, out / f"{STUDY}.png")
  payload = {"run_dir": str(run_dir), "figures": [figure.name], "curve": rows, **curve_summary(rows)}
  return common.finish(out, STUDY, budget, payload)


if __name__ == "__main__":
  main()
