"""A small looping GIF of the shipped stage-1 skills (``pretrained:max``) for the README.

The shipped tracker is rolled deterministically (randomization off, falls shown) from the first frame of a
few clips, exactly as ``vqloco render`` does (vqloco.render.rollout_imitation), rendered small without shadows
(software GL is slow) with the reference as a light ghost, labelled, and written as one GIF at a reduced frame
rate so that it stays under ``--max-mb``:

  nice -n 5 python benchmarks/shipped_skills_gif.py --out docs/images/shipped_skills.gif

Prints per clip how long the policy kept up and its joint RMSE against the reference.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np

import vqloco  # noqa: F401  (sets XLA_FLAGS and MUJOCO_GL before JAX and MuJoCo start)

DEFAULT_CLIPS = ("walk_circle:3", "trot_straight:3", "jump_standing:4", "sit:5")  # clip:seconds
SKILLS = "pretrained:max"


def label_frames(frames: np.ndarray, text: str) -> np.ndarray:
  """Draws ``text`` in the top-left corner of every frame (uint8 [T, H, W, 3] -> same)."""
  from PIL import Image, ImageDraw  # noqa: PLC0415

  out = np.empty_like(frames)
  for i, frame in enumerate(frames):
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, 0, 8 + 7 * len(text), 18), fill=(255, 255, 255))
    draw.text((4, 4), text, fill=(20, 20, 20))
    out[i] = np.asarray(image)
  return out


def encode_gif(frames: np.ndarray, fps: float) -> bytes:
  """uint8 [T, H, W, 3] frames as a looping GIF (one adaptive palette per frame)."""
  from PIL import Image  # noqa: PLC0415

  images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
  buffer = io.BytesIO()
  images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=int(round(1000 / fps)),
                 loop=0, optimize=True, disposal=1)
  return buffer.getvalue()


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("--out", type=Path, default=Path("docs/images/shipped_skills.gif"))
  parser.add_argument("--clips", nargs="+", default=list(DEFAULT_CLIPS), help="CLIP or CLIP:SECONDS")
  parser.add_argument("--seconds", type=float, default=3.0, help="seconds of a clip given without them")
  parser.add_argument("--width", type=int, default=320)
  parser.add_argument("--height", type=int, default=240)
  parser.add_argument("--fps", type=float, default=10.0, help="GIF frame rate (the control rate is 30)")
  parser.add_argument("--max-mb", type=float, default=3.0)
  args = parser.parse_args(argv)

  from vqloco import render  # noqa: PLC0415
  from vqloco.training import evaluate, policy_io  # noqa: PLC0415

  reason = render.check_rendering()
  if reason is not None:
    print(f"shipped_skills_gif: cannot render: {reason}", file=sys.stderr)
    return 2
  policy = policy_io.load_policy(SKILLS)
  env = render.make_render_env(policy, SKILLS)
  horizons = evaluate.clip_steps(env.library, env.dt)
  stride = max(1, int(round(1.0 / (env.dt * args.fps))))  # 30 Hz control rate / stride
  style = render.RenderStyle(shadows=False)
  pieces, report = [], []
  for spec in args.clips:
    clip, _, seconds = spec.partition(":")
    clip_id = env.library.clip_index(clip)
    steps = max(1, min(int(round(float(seconds or args.seconds) / env.dt)), int(horizons[clip_id])))
    start = time.perf_counter()
    roll = render.rollout_imitation(policy, env, clip_id, steps)
    frames = render.render_frames(roll.qpos[::stride], roll.ref_qpos[::stride], width=args.width,
                                  height=args.height, style=style)
    pieces.append(label_frames(frames, f"{SKILLS}  {clip}  (light: the reference)"))
    j = env.physics.robot.joint_qpos_adr
    rmse = float(np.sqrt(np.mean((roll.qpos[:, j] - roll.ref_qpos[:, j]) ** 2)))
    report.append({"clip": clip, "seconds": len(roll.qpos) * env.dt, "ended": roll.ended,
                   "joint_rmse_rad": rmse, "wall_s": time.perf_counter() - start})
    print(json.dumps(report[-1]))
  data = encode_gif(np.concatenate(pieces), 1.0 / (env.dt * stride))
  if len(data) > args.max_mb * 2**20:
    print(f"shipped_skills_gif: {len(data) / 2**20:.2f} MB > --max-mb {args.max_mb}; lower --fps, --seconds "
          "or the frame size", file=sys.stderr)
    return 2
  args.out.parent.mkdir(parents=True, exist_ok=True)
  args.out.write_bytes(data)
  print(f"wrote {args.out} ({len(data) / 2**20:.2f} MB, {sum(len(p) for p in pieces)} frames)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
