"""The real Max clips with their feet kept above the floor (vqloco.motion.floor): a repaired copy to train on,
and how much each clip needed.

Reads Max JSON clips (default: the shared data's ``lifelike_max_motions`` folder), repairs every clip whose
feet go below the floor or whose joints leave the MJCF ranges, and writes them all to one clip ``.npz``
(a clip spec: ``vqloco train-imitation --clips builtin OUT.npz``), with the per-clip report as JSON beside it.

  python benchmarks/floor_repair.py --out runs/max_clips_floor.npz \
      --json benchmarks/results/floor_repair.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import vqloco  # noqa: E402,F401  (XLA flags, compile cache)

from vqloco import paths  # noqa: E402
from vqloco import robot as robot_lib  # noqa: E402
from vqloco.motion import clip as clip_lib  # noqa: E402
from vqloco.motion import floor, formats  # noqa: E402


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  parser.add_argument("clips", nargs="*", help="Max JSON clip files or folders (default: the shared data's "
                      "lifelike_max_motions)")
  parser.add_argument("--out", required=True, help="the repaired clips, one .npz")
  parser.add_argument("--json", help="also write the per-clip report here")
  args = parser.parse_args(argv)
  sources = args.clips
  if not sources:
    data = paths.shared_data_dir()
    if data is None:
      parser.error(f"no clips given and no shared data (set ${paths.DATA_ENV_VAR})")
    sources = [str(data / "lifelike_max_motions")]
  robot = robot_lib.make_robot()
  start = time.perf_counter()
  clips = formats.load_clips(sources)
  repaired, reports = [], {}
  print(f"{'clip':28s} {'lowest m':>9s} {'-> m':>7s} {'frames below':>12s} {'outside range':>13s} "
        f"{'changed':>8s} {'max speed rad/s':>16s}")
  for clip in clips:
    out, report = floor.repair_floor_penetration(clip, robot)
    repaired.append(out)
    reports[clip.name] = report
    print(f"{clip.name:28s} {report['lowest_before_m']:9.3f} {report['lowest_after_m']:7.3f} "
          f"{report['frames_below_before']:12.3f} {report['frames_outside_range_before']:13.3f} "
          f"{report['changed_fraction']:8.3f} {report['max_joint_speed_before']:7.1f} -> "
          f"{report['max_joint_speed_after']:5.1f}")
  clip_lib.save_clips(args.out, repaired)
  print(f"wrote {len(repaired)} clips -> {args.out} ({time.perf_counter() - start:.1f} s)")
  if args.json:
    Path(args.json).write_text(json.dumps({"config": vars(floor.FloorRepairConfig()), "clips": reports},
                                          indent=2) + "\n")
  return 0


if __name__ == "__main__":
  sys.exit(main())
