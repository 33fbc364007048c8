"""Retargeting speed on a 1-minute, 60 fps clip (3600 frames): compile time and frames per second.

Source: the first 3600 frames of the real ``dog_walk09`` take when the shared data is there, else a minute
of synthetic dog (walk, trot, sprint clips joined end to end). Timed separately:

* compile: first IK solve minus a steady one (the JAX persistent compilation cache is off here);
* IK: ``Retargeter.solve`` on the 3600 frames of trunk-frame targets (the jitted Gauss-Newton);
* end to end: ``retarget_clip`` (contacts, scaling, targets, IK, FK feet, report, gait labels).

Goal (issue 3): >= 600 frames/s end to end on 2 CPU cores, i.e. 10x real time.

  python benchmarks/retarget.py --repeats 5 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("VQLOCO_JAX_CACHE", "off")  # time real compilation

import numpy as np  # noqa: E402

import vqloco  # noqa: E402, F401  (XLA flags before JAX starts)
from vqloco import paths  # noqa: E402
from vqloco.motion import keypoints as kp_lib  # noqa: E402
from vqloco.motion import retarget as rt  # noqa: E402
from vqloco.motion import synthetic as syn  # noqa: E402

FRAMES = 3600


def one_minute_clip() -> kp_lib.KeypointClip:
  """3600 frames of dog keypoints: real mocap if available, else joined synthetic clips."""
  data = paths.shared_data_dir()
  path = data / "dog_mocap" / "dog_walk09_joint_pos.txt" if data else None
  if path is not None and path.is_file():
    return kp_lib.read_dog_mocap(path).trimmed(0, FRAMES)
  parts, offset = [], np.zeros(3)
  for recipe in ("walk_straight", "trot_straight", "sprint_turns", "walk_circle", "trot_square"):
    pos = syn.generate_clip(recipe).positions
    parts.append(pos - pos[:1, :1] * [1, 1, 0] + offset)
    offset = parts[-1][-1, 0] * [1, 1, 0]
  positions = np.concatenate(parts)[:FRAMES]
  return kp_lib.KeypointClip("synthetic_minute", "synthetic", 60.0, positions, kp_lib.DOG_MOCAP_KEYPOINTS)


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--repeats", type=int, default=3)
  parser.add_argument("--json", default=None, help="write the results here")
  args = parser.parse_args()
  clip = one_minute_clip()
  retargeter = rt.make_retargeter()
  scaling = rt.estimate_scaling([clip], retargeter.legs, retargeter.config)
  ft = rt.compute_foot_targets(clip, retargeter.legs, scaling, retargeter.config)
  local = np.einsum("tji,tkj->tki", ft.root_rot, ft.targets - ft.root_pos[:, None])
  up, lift = ft.root_rot[:, 2], ft.root_pos[:, 2] - retargeter.legs.foot_radius

  start = time.perf_counter()
  retargeter.solve(local, up=up, lift=lift)
  first = time.perf_counter() - start
  ik = []
  for _ in range(args.repeats):
    start = time.perf_counter()
    retargeter.solve(local, up=up, lift=lift)
    ik.append(time.perf_counter() - start)
  rt.retarget_clip(retargeter, clip, scaling=scaling)  # compiles the FK of the report
  full = []
  for _ in range(args.repeats):
    start = time.perf_counter()
    rt.retarget_clip(retargeter, clip, scaling=scaling)
    full.append(time.perf_counter() - start)
  result = {
      "clip": clip.name,
      "frames": clip.num_frames,
      "fps": clip.fps,
      "cpu_count": os.cpu_count(),
      "compile_s": first - float(np.median(ik)),
      "ik_s": float(np.median(ik)),
      "ik_frames_per_s": clip.num_frames / float(np.median(ik)),
      "end_to_end_s": float(np.median(full)),
      "end_to_end_frames_per_s": clip.num_frames / float(np.median(full)),
      "realtime_factor": clip.num_frames / clip.fps / float(np.median(full)),
  }
  for key, value in result.items():
    print(f"{key:>24s}: {value:.3f}" if isinstance(value, float) else f"{key:>24s}: {value}")
  if args.json:
    with open(args.json, "w") as f:
      json.dump(result, f, indent=2)


if __name__ == "__main__":
  main()
