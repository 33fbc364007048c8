"""What the reference asks of the robot where the tracker falls: joint and root speeds before each fall of a
failure map, against the same clip's other moments.

Reads a failure map (``benchmarks/train_eval_gap.py --failure-map``: per clip, the clip times of the falls)
and the clips it was made on, and reports per clip, over the ``--window`` seconds before each fall and before
every other moment of the clip (each 0.1 s: the base rate): the highest reference joint speed as a fraction of
the robot's joint speed limit (the worst joint; the Max's URDF: 20 / 20 / 33 rad/s for abduction / hip /
knee) and the highest horizontal root speed. A fall where the reference is at or beyond the limits is one no
recipe may pass on this robot; a fall at ordinary demands is the recipe's.

  python benchmarks/fall_demands.py benchmarks/results/failure_map_15024.json \
      --clips benchmarks/long_run/state/clips.npz --json benchmarks/results/fall_demands_15024.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from vqloco import robots  # noqa: E402
from vqloco.motion import clip as clip_lib  # noqa: E402

BASE_STEP_S = 0.1  # spacing of the base-rate windows


def speeds(clip: clip_lib.MotionClip, velocity_limit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(t [T-1] s, the worst joint's speed / its limit [T-1], horizontal root speed [T-1] m/s) between frames."""
  dt = 1.0 / float(clip.fps)
  joint = np.abs(np.diff(np.asarray(clip.joint_pos, np.float64), axis=0)) / dt
  root = np.linalg.norm(np.diff(np.asarray(clip.root_pos, np.float64)[:, :2], axis=0), axis=1) / dt
  return np.arange(len(root)) * dt, (joint / velocity_limit).max(axis=1), root


def window_peaks(t: np.ndarray, values: np.ndarray, ends: np.ndarray, window_s: float) -> np.ndarray:
  """The highest value in [end - window, end] for each end (nan where a window holds no sample)."""
  out = np.full(len(ends), np.nan)
  for i, end in enumerate(ends):
    sel = (t >= end - window_s) & (t <= end)
    if sel.any():
      out[i] = values[sel].max()
  return out


def clip_demands(clip: clip_lib.MotionClip, fall_times_s: list[float], velocity_limit: np.ndarray,
                 window_s: float) -> dict:
  """One clip's row: the mean peaks before its falls and before every other moment, and the clip's maxima."""
  t, joint, root = speeds(clip, velocity_limit)
  base = np.arange(window_s, t[-1] + 1e-9, BASE_STEP_S) if len(t) else np.zeros(0)
  falls = np.asarray(fall_times_s, np.float64)
  row = {"falls": len(falls), "joint_speed_ratio_max": float(joint.max()) if len(t) else float("nan"),
         "root_speed_max_m_s": float(root.max()) if len(t) else float("nan")}
  for name, values in (("joint_speed_ratio", joint), ("root_speed_m_s", root)):
    at_base = window_peaks(t, values, base, window_s)
    row[f"{name}_base"] = float(np.nanmean(at_base)) if np.isfinite(at_base).any() else float("nan")
    at_falls = window_peaks(t, values, falls, window_s)
    row[f"{name}_at_falls"] = float(np.nanmean(at_falls)) if np.isfinite(at_falls).any() else float("nan")
    row[f"{name}_per_fall"] = [float(v) for v in at_falls]
    if name == "joint_speed_ratio":
      row["base_at_or_over_limit_fraction"] = float(np.mean(at_base >= 1.0)) if len(base) else float("nan")
  row["falls_at_or_over_limit"] = int(np.sum(np.asarray(row["joint_speed_ratio_per_fall"]) >= 1.0))
  return row


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("failure_map", help="a failure map JSON of benchmarks/train_eval_gap.py --failure-map")
  parser.add_argument("--clips", required=True, help="the clip file the map was made on (e.g. the run's clips.npz)")
  parser.add_argument("--robot", default="max", help="the robot whose joint speed limits apply")
  parser.add_argument("--window", type=float, default=0.3, help="seconds before a fall (or a base moment)")
  parser.add_argument("--json", help="write the per-clip rows here")
  args = parser.parse_args(argv)
  if not args.window > 0:
    parser.error(f"--window must be > 0 seconds, got {args.window}")
  try:
    fmap = json.loads(Path(args.failure_map).read_text())
    per_clip = fmap["clips"]
    if not isinstance(per_clip, dict):
      raise TypeError
  except (OSError, json.JSONDecodeError, KeyError, TypeError):
    parser.error(f"{args.failure_map}: expected a failure map JSON with a 'clips' object "
                 "(benchmarks/train_eval_gap.py --failure-map)")
  clips = {c.name: c for c in clip_lib.read_clips_file(args.clips)[0]}
  missing = sorted(set(per_clip) - set(clips))
  if missing:
    parser.error(f"{args.clips}: lacks the failure map's clips {missing[:5]}")
  try:
    spec = robots.get_spec(args.robot)
  except ValueError as e:
    parser.error(f"--robot: {e}")
  limit = np.asarray(spec.per_joint(spec.velocity_limits), np.float64)
  rows = {name: {"gait_class": entry.get("gait_class"),
                 **clip_demands(clips[name], entry["fall_times_s"], limit, args.window)}
          for name, entry in per_clip.items()}
  print(f"{'clip':28s} falls | joint speed / limit: falls  base  max | root m/s: falls  base  max | falls >= limit")
  for name, r in rows.items():
    if r["falls"]:
      print(f"{name:28s} {r['falls']:5d} | {r['joint_speed_ratio_at_falls']:24.2f} {r['joint_speed_ratio_base']:5.2f} "
            f"{r['joint_speed_ratio_max']:4.2f} | {r['root_speed_m_s_at_falls']:15.2f} {r['root_speed_m_s_base']:5.2f} "
            f"{r['root_speed_max_m_s']:4.2f} | {r['falls_at_or_over_limit']}")
  falls = sum(r["falls"] for r in rows.values())
  over = sum(r["falls_at_or_over_limit"] for r in rows.values())
  base = [r["base_at_or_over_limit_fraction"] for r in rows.values() if r["falls"]]
  print(f"falls with the reference at or over a joint speed limit in the {args.window} s before: {over} of {falls}; "
        f"moments of the same clips with it: {np.nanmean(base):.0%}" if falls else "no falls in the map")
  if args.json:
    Path(args.json).write_text(json.dumps({"failure_map": str(args.failure_map), "clips": str(args.clips),
                                           "robot": args.robot, "window_s": args.window,
                                           "velocity_limit_rad_s": limit.tolist(), "rows": rows}, indent=2) + "\n")
  return 0


if __name__ == "__main__":
  sys.exit(main())
