"""Evaluate a stage-2 run under the evaluation protocol and ship it as the ``pretrained:NAME`` gait policy.

  python benchmarks/ship_stage2.py runs/stage2_max/gait --demos-info runs/stage2_max/stdout.log

1. ``evaluate-gait``: the protocol's randomization (4 episodes per command, the headline) beside the nominal
   block, the Fig. 9 grid, heights, switches and the scripted stick square
   (``benchmarks/results/stage2_<name>/eval.json`` + ``grid.csv`` + ``fig9_velocity_tracking.png``);
2. ``stick --path square`` on the run (``stick_square/``: CSV, plot, summary.json);
3. :func:`vqloco.pretrained.ship_stage2`: ``vqloco/pretrained/<name>/stage2`` and the ``stage2`` entry of
   its ``record.json`` (provenance and the evaluation without its per-cell grid);
4. ``vqloco export pretrained:<name> --stage 2`` into ``vqloco/pretrained/<name>/export_stage2`` (what
   ``vqloco play pretrained:<name>`` runs, so a fresh install does not export first).

The stage-2 run must have been trained over the shipped stage 1: ``train-gait --stage1 pretrained:NAME``, or
``--stage1`` the stage-1 run directory shipped as it (its frozen decoder is compared bitwise with the shipped
stage 1's before anything is evaluated; the shipped config then names ``pretrained:NAME``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("run_dir", help="the stage-2 run directory (trained over the shipped stage 1 of pretrained:NAME)")
  parser.add_argument("--name", default="max", help="the skill set (pretrained:NAME)")
  parser.add_argument("--out", default=None, help="results folder (default benchmarks/results/stage2_NAME)")
  parser.add_argument("--episodes", type=int, default=4, help="randomized episodes per command")
  parser.add_argument("--recipe", default="", help="the training command, for the record")
  parser.add_argument("--eval-json", default=None,
                      help="an evaluate-gait JSON of the run's latest checkpoint (default 4 episodes) to ship with "
                           "instead of evaluating again; copied into the results folder")
  args = parser.parse_args(argv)
  sys.path.insert(0, str(REPO))
  from vqloco import paths, pretrained  # noqa: PLC0415
  from vqloco.export import export as export_lib  # noqa: PLC0415
  from vqloco.commands import stick_rollout  # noqa: PLC0415
  from vqloco.training import checkpoint, gait, gait_eval, policy_io  # noqa: PLC0415

  run_dir = Path(args.run_dir)
  out = Path(args.out or REPO / "benchmarks" / "results" / f"stage2_{args.name}")
  run = gait.load_gait_run_config(run_dir)
  step = checkpoint.latest_step(run_dir)
  try:  # before the evaluation: a run trained over another stage 1 is refused in seconds, not after minutes
    pretrained.check_trained_over(gait.load_gait_policy(run_dir, step),
                                  policy_io.load_policy(paths.resolve_run_dir(f"pretrained:{args.name}", "stage1")),
                                  str(run_dir))
  except ValueError as e:
    raise SystemExit(f"ship_stage2: {e}") from None
  extra = checkpoint.load_extra_json(run_dir, step) or {}
  t0 = time.time()
  if args.eval_json is not None:
    result = json.loads(Path(args.eval_json).read_text())
    if result["meta"]["step"] != step or result["meta"]["randomization"] != "protocol":
      raise SystemExit(f"ship_stage2: {args.eval_json}: meta.step / meta.randomization must be {step} / "
                       f"'protocol' (the protocol's randomized evaluation of the checkpoint; an evaluate-gait "
                       f"JSON from before 2026-12-25 says 'as trained': evaluate again), got "
                       f"{result['meta']['step']} / {result['meta']['randomization']!r}")
  else:
    result = gait_eval.evaluate_gait(run_dir, json_path=out / "eval.json", out_dir=out,
                                     config=gait_eval.GaitEvalConfig(episodes=args.episodes))
  print(f"evaluated checkpoint {step} in {time.time() - t0:.0f} s")
  stick = stick_rollout.run_stick(run_dir, "square", out / "stick_square")
  provenance = {"run": str(run_dir), "iteration": step, "env_steps": int(extra.get("env_steps", 0)),
                "train_walltime_h": float(extra.get("walltime_s", 0.0)) / 3600, "stage1": run.stage1,
                "shipped": time.strftime("%Y-%m-%d"), "recipe": args.recipe}
  folder = pretrained.ship_stage2(run_dir, args.name, provenance=provenance, evaluation=result)
  export_dir = paths.pretrained_export_dir(args.name, 2)
  info = export_lib.export_policy(f"pretrained:{args.name}", export_dir, stage=2)
  print(f"exported -> {export_dir}: {', '.join(info['files'])}")
  summary = {k: v for k, v in result.items() if k != "grid"}
  summary["stick_square_run"] = {k: stick[k] for k in ("speed_error_m_s", "heading_error_deg", "stalled_s", "fell")}
  print(json.dumps(summary, indent=1, default=str)[:4000])
  print(f"shipped -> {folder}")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
