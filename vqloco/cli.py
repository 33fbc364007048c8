"""The ``vqloco`` command: a thin layer over the library.

  vqloco demo [--num-envs N] [--seconds S]
  vqloco motions info PATH... [--plot stats.png]
"""

from __future__ import annotations

import argparse
import sys

import vqloco  # noqa: F401  (XLA flags before JAX starts)


def _cmd_demo(args: argparse.Namespace) -> int:
  from vqloco import demo  # noqa: PLC0415

  config = demo.DemoConfig(num_envs=args.num_envs, seconds=args.seconds, seed=args.seed)
  result = demo.run_stand_demo(config)
  return 0 if result["all_standing"] else 1


def _cmd_motions_info(args: argparse.Namespace) -> int:
  from vqloco.motion import info  # noqa: PLC0415

  clips = info.load_for_info(args.paths)
  print(info.format_info_table(clips))
  if args.plot:
    from vqloco.motion import plot  # noqa: PLC0415

    plot.plot_gait_minutes(clips, args.plot)
    print(f"wrote {args.plot}")
  return 0


def build_parser() -> argparse.ArgumentParser:
  parser = argparse.ArgumentParser(prog="vqloco", description="Highly dynamic quadruped behaviours from dog mocap.")
  sub = parser.add_subparsers(dest="command", required=True)

  demo = sub.add_parser("demo", help="run the end-to-end demo on built-in defaults")
  demo.add_argument("--num-envs", type=int, default=64)
  demo.add_argument("--seconds", type=float, default=2.0)
  demo.add_argument("--seed", type=int, default=0)
  demo.set_defaults(func=_cmd_demo)

  motions = sub.add_parser("motions", help="inspect motion clips and libraries")
  motions_sub = motions.add_subparsers(dest="motions_command", required=True)
  info = motions_sub.add_parser("info", help="per-clip duration, fps, speed/height ranges, gait minutes")
  info.add_argument("paths", nargs="+", help="clip files (.json/.txt Max format, .npz) or folders, or 'builtin'")
  info.add_argument("--plot", default=None, help="write a minutes-per-gait bar chart (paper Fig. 2)")
  info.set_defaults(func=_cmd_motions_info)
  return parser


def main(argv: list[str] | None = None) -> int:
  args = build_parser().parse_args(argv)
  try:
    return int(args.func(args) or 0)
  except (FileNotFoundError, ValueError) as err:
    print(f"vqloco: error: {err}", file=sys.stderr)
    return 2


if __name__ == "__main__":
  sys.exit(main())
