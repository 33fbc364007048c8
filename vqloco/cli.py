"""The ``vqloco`` command: a thin layer over the library.

  vqloco [--cpu-devices N] COMMAND ...   (N forced XLA-CPU devices for data-parallel training, see README)
  vqloco demo [--out DIR] [--minutes M] | vqloco demo --stand [--num-envs N] [--seconds S] [--robot R]
  vqloco motions info PATH... [--plot stats.png] [--robot R]
  vqloco motions plot LIB --clip NAME --out fig.png [--robot R]
  vqloco retarget INPUT... --out LIB.npz [--report REPORT.json] [--format dog_mocap|npz] [--robot R]
  vqloco train-imitation [--config FILE] [--set key=value ...] --out RUN_DIR [--clips builtin|PATH ...]
                         [--minutes M | --iterations N] [--resume] [--eval-every N] [--robot R]
  vqloco evaluate-imitation RUN_DIR --json OUT [--clips ...] [--episodes N] [--randomization on off] [--friction F]
  vqloco render RUN_DIR --clip NAME --out video.mp4 [--seconds S] [--gif] [--width W --height H]
  vqloco record-demos STAGE1_RUN --out demos.npz [--seconds-per-clip S] [--starts-per-clip N] [--randomization]
  vqloco train-gait --stage1 STAGE1_RUN --demos demos.npz --out RUN_DIR [--config F] [--set k=v ...]
                    [--minutes M | --iterations N] [--resume]
  vqloco evaluate-gait RUN_DIR --json OUT [--out-dir DIR] [--seconds S]
  vqloco compare-gait A/eval.json B/eval.json --labels "Δq̇" "Δq" --out fig9_side_by_side.png
  vqloco stick RUN_DIR --path square|stop_sit|run|jump|FILE.csv --out DIR
  vqloco export RUN_DIR|pretrained:max --out DIR
  vqloco sim2sim DIR [--clip NAME ... | --stick PATH] --json OUT [--latency-ms L] [--obs-noise S] [--randomization]
  vqloco play [RUN_DIR|EXPORT_DIR|pretrained:max] [--port P] [--stage1 [--clip NAME]]
  vqloco launch --processes N [--port P] -- COMMAND ...   (N local processes of one jax.distributed run)

Every command checks its inputs and outputs before working (vqloco.validate). Errors are one line on stderr,
``vqloco COMMAND: error: ...`` with exit status 2; an unexpected exception is one line naming the command,
its input and the exception, with a hint to rerun with ``--debug`` (which shows the traceback). ``--force``
accepts input data outside the plausible ranges (frame rates, units). SIGINT / SIGTERM stop ``train-*`` at
the next iteration boundary with a checkpoint and ``summary.json`` (exit status 130 / 143); other commands
stop at once, leaving no half-written file.

``--robot R`` picks a registered robot (vqloco.robots: max, the default, or go2); later commands of a run
(evaluate, render, record-demos, train-gait) take the robot from the run.
"""

from __future__ import annotations

import argparse
import signal
import sys
import traceback
from pathlib import Path

import vqloco  # noqa: F401  (XLA flags before JAX starts)
from vqloco import interrupt
from vqloco.validate import outputs


def _cmd_demo(args: argparse.Namespace) -> int:
  if args.stand:
    from vqloco import stand_check  # noqa: PLC0415

    config = stand_check.StandCheckConfig(num_envs=args.num_envs, seconds=args.seconds, seed=args.seed,
                                          robot=args.robot)
    result = stand_check.run_stand_check(config)
    return 0 if result["all_standing"] else 1
  from vqloco import end_to_end  # noqa: PLC0415

  end_to_end.run_story(end_to_end.StoryConfig(out_dir=args.out, minutes=args.minutes, seed=args.seed))
  return 0


def _load_clips_arg(paths: list[str], robot: str, force: bool = False):
  """Clips of clip specs: files/folders, ``builtin`` or ``builtin:PATTERN,...`` (vqloco.motion.clip_spec;
  built-in clips retargeted to ``robot``; ``force``: accept implausible clips, vqloco.validate.motion)."""
  from vqloco import robot as robot_lib  # noqa: PLC0415
  from vqloco.motion import clip_spec  # noqa: PLC0415

  return clip_spec.resolve_clips(paths, robot_lib.make_robot(spec=robot), force)[0]


def clip_spec_is_builtin(spec: str) -> bool:
  """Whether ``spec`` names built-in clips (``builtin`` or ``builtin:PATTERN,...``)."""
  from vqloco.motion import clip_spec  # noqa: PLC0415

  return clip_spec.is_builtin(spec)


def format_motion_table(clips) -> str:
  """One line per clip (duration, fps, speed and height ranges, jumps, gait seconds) and the gait minutes."""
  from vqloco import motion  # noqa: PLC0415

  gaits = motion.GAITS
  header = (f"{'clip':28s} {'dur s':>6s} {'fps':>5s} {'speed p50/p95/max m/s':>22s} "
            f"{'height min/med/max m':>21s} {'jumps':>5s}  " + " ".join(f"{g:>5s}" for g in gaits))
  lines = [header, "-" * len(header)]
  for clip in clips:
    st = motion.clip_stats(clip)
    lines.append(
        f"{st['name'][:28]:28s} {st['duration_s']:6.1f} {st['fps']:5.0f} "
        f"{st['speed_median']:6.2f} /{st['speed_p95']:5.2f} /{st['speed_max']:5.2f}   "
        f"{st['height_min']:5.2f} /{st['height_median']:5.2f} /{st['height_max']:5.2f}  {st['num_jumps']:5d}  "
        + " ".join(f"{st['gait_seconds'][g]:5.1f}" for g in gaits)
    )
  minutes = motion.gait_minutes(clips)
  total = sum(c.duration for c in clips) / 60
  lines.append("-" * len(header))
  lines.append(f"{len(clips)} clips, {total:.2f} min; gait minutes: "
               + ", ".join(f"{g} {minutes[g]:.2f}" for g in gaits))
  return "\n".join(lines)


def _cmd_motions_info(args: argparse.Namespace) -> int:
  if args.plot:
    outputs.check_output_file(args.plot, "--plot", outputs.PLOT_SUFFIXES, inputs=args.paths)
  clips = _load_clips_arg(args.paths, args.robot, args.force)
  print(format_motion_table(clips))
  if args.plot:
    from vqloco.motion import plot  # noqa: PLC0415

    plot.plot_gait_minutes(clips, args.plot)
    print(f"wrote {args.plot}")
  return 0


def _cmd_motions_plot(args: argparse.Namespace) -> int:
  from vqloco.motion import plot  # noqa: PLC0415

  outputs.check_output_file(args.out, "--out", outputs.PLOT_SUFFIXES, inputs=[args.library])
  source = _load_clips_arg([args.library], args.robot) if clip_spec_is_builtin(args.library) else args.library
  plot.plot_clip(source, args.clip, args.out)
  print(f"wrote {args.out}")
  return 0


def _cmd_retarget(args: argparse.Namespace) -> int:
  from vqloco.motion import clip as clip_lib, retarget  # noqa: PLC0415

  from vqloco import robot as robot_lib  # noqa: PLC0415

  outputs.check_output_file(args.out, "--out", (".npz",), inputs=args.inputs)
  if args.report:
    outputs.check_output_file(args.report, "--report", (".json",), inputs=args.inputs)
  outputs.check_distinct({"--out": args.out, "--report": args.report})
  clips, report = retarget.retarget_files(args.inputs, format=args.format, robot=robot_lib.make_robot(spec=args.robot),
                                          force=args.force)
  clip_lib.save_clips(args.out, clips)
  print(f"retargeted {len(clips)} clips to the {args.robot} -> {args.out}")
  for name, row in report.items():
    print(f"  {name:24s} {row['frames']:6d} frames  foot error {row['foot_error_mm_mean']:6.2f}/"
          f"{row['foot_error_mm_max']:6.1f} mm  skate {row['skate_mm_per_s']:5.2f} mm/s  "
          f"footfall {row['footfall_agreement']:.3f}  limits {row['joint_limit_violations']}  {row['solve_s']:.2f} s")
  if args.report:
    retarget.write_report(report, args.report)
    print(f"wrote {args.report}")
  return 0


def _reports() -> bool:
  """Whether this process prints a training command's result: process 0 of a multi-process run (the others
  trained the same parameters), or the only one."""
  from vqloco import distributed  # noqa: PLC0415

  return distributed.is_primary()


def _cmd_train_imitation(args: argparse.Namespace) -> int:

  from vqloco.training import imitation, policy_io  # noqa: PLC0415
  from vqloco.validate import run_dirs  # noqa: PLC0415

  out = run_dirs.check_training_run_dir(args.out, args.resume, run_dirs.STAGE1)
  if args.resume:
    run_dirs.check_resumable(out)
  saved = out / "config.json"
  if args.resume and saved.is_file() and args.config is None and not args.set:
    run = policy_io.load_run_config(out)  # continue with the run's own config
    config, env_config = run.train, run.env
  else:
    config, env_config = imitation.load_configs(args.config, args.set, robot=args.robot)
  if args.clips is not None:
    clips = args.clips
  elif args.resume and saved.is_file():
    clips = list(policy_io.load_run_config(out).clip_sources)
  else:
    clips = "builtin"
  with interrupt.stop_on_signals() as stop:
    summary = imitation.train_imitation(
        config, clips=clips, run_dir=out, iterations=args.iterations, minutes=args.minutes,
        resume=args.resume, env_config=env_config, eval_every=args.eval_every,
        eval_randomized_episodes=args.eval_randomized_episodes, init_from=args.init_from, force=args.force,
        stop=stop, eval_clips=args.eval_clips,
    )
  if stop:
    return _report_stop(args, summary, stop)
  if not _reports():
    return 0
  m = summary["metrics"]
  print(f"trained {summary['iterations']} iterations ({summary['env_steps']} env steps, "
        f"{summary['walltime_s']:.0f} s) -> {out}")
  nan = float("nan")
  print(f"  episode return {m.get('train/episode_return', nan):.3f}, normalized "
        f"{m.get('episode/normalized_return', nan):.3f}, perplexity {m.get('vq/perplexity', nan):.1f}, "
        f"env steps/s {m.get('train/env_steps_per_s', nan):.0f}")
  if summary["eval"]:
    print(f"  eval normalized return {summary['eval']['eval/normalized_return']:.3f}, success "
          f"{summary['eval']['eval/success_rate']:.2f}")
  return 0


def _cmd_evaluate_imitation(args: argparse.Namespace) -> int:
  from vqloco.training import evaluate  # noqa: PLC0415

  settings = [r == "on" for r in args.randomization]
  result = evaluate.evaluate_imitation(
      args.run_dir, clips=args.clips, episodes=args.episodes, randomization=settings, json_path=args.json,
      friction=args.friction, force=args.force,
  )
  labels = [(k, b) for k, b in (("randomization_on", "rand."), ("randomization_off", "nominal"))
            if k in result[result["meta"]["clips"][0]]]
  print(f"{'clip':28s} {'class':>5s}" + "".join(f" {b + ' return':>14s} {'success':>7s}" for _, b in labels)
        + f" {'joint rmse':>10s} {'root err m':>10s} {'slip m/s':>8s}")
  for name in result["meta"]["clips"]:
    row = result[name]
    print(f"{name[:28]:28s} {row['gait_class']:>5s}"
          + "".join(f" {row[k]['normalized_return']:14.3f} {row[k]['success_rate']:7.2f}" for k, _ in labels)
          + f" {row['joint_rmse_rad']:10.3f} {row['root_pos_error_m']:10.3f} {row['stance_slip_m_s']:8.3f}")
  print(evaluate.format_protocol_table(result))
  print(f"wrote {args.json}")
  return 0


def _cmd_render(args: argparse.Namespace) -> int:
  from vqloco import render  # noqa: PLC0415

  style = render.RenderStyle(ghost_layout=args.ghost, shadows=not args.no_shadows)
  try:
    result = render.render_imitation(
        args.run_dir, args.clip, args.out, seconds=args.seconds, gif=args.gif,
        early_termination=args.early_termination, width=args.width, height=args.height, style=style,
        camera=render.CameraConfig(target=args.follow),
    )
  except render.RenderingUnavailableError as err:
    print(f"vqloco render: error: {_one_line(err)}", file=sys.stderr)
    return 2
  print(f"rendered {result['frames']} frames ({result['seconds']:.2f} s, ended: {result['ended']}) of "
        f"{result['clip']} at checkpoint {result['checkpoint_step']}: joint RMSE "
        f"{result['joint_rmse_rad']:.3f} rad, root error {result['root_pos_error_m']:.3f} m")
  for path in result["paths"]:
    print(f"wrote {path}")
  return 0


# ------------------------------------------------------------------------------------ stage 2 (gait)


def _cmd_record_demos(args: argparse.Namespace) -> int:
  from vqloco.training import demo_pairs  # noqa: PLC0415

  info = demo_pairs.record_demos(args.stage1_run, args.out, seconds_per_clip=args.seconds_per_clip,
                            randomization=args.randomization, episodes_per_clip=args.episodes_per_clip,
                            seed=args.seed, starts_per_clip=args.starts_per_clip)
  gaits = ", ".join(f"{g} {n}" for g, n in info["steps_per_gait"].items() if n)
  print(f"recorded {info['pairs']} (s^p, a) pairs ({gaits}) -> {info['path']}")
  return 0


def _cmd_train_gait(args: argparse.Namespace) -> int:

  from vqloco.training import gait, gait_config, policy_io  # noqa: PLC0415
  from vqloco.validate import run_dirs  # noqa: PLC0415

  out = run_dirs.check_training_run_dir(args.out, args.resume, run_dirs.STAGE2)
  if args.resume:
    run_dirs.check_resumable(out)
  run_dirs.check_trained_run(args.stage1, run_dirs.STAGE1, "--stage1")
  if args.resume and (out / "config.json").is_file() and args.config is None and not args.set:
    run = gait.load_gait_run_config(out)  # continue with the run's own config
    config, env_config = run.train, run.env
  else:
    stage1_env = policy_io.load_run_config(args.stage1).env
    config, env_config = gait_config.load_gait_configs(args.config, args.set, stage1_env)
  if args.eval_every < 0 or args.eval_episodes < 1:
    raise ValueError(f"--eval-every must be >= 0 and --eval-episodes >= 1, got {args.eval_every} and "
                     f"{args.eval_episodes}")
  evaluate = None
  if args.eval_every:
    from vqloco.training import gait_eval  # noqa: PLC0415

    evaluate = gait_eval.PeriodicEvaluator(episodes=args.eval_episodes)
  with interrupt.stop_on_signals() as stop:
    summary = gait.train_gait_activation(
        config, args.stage1, demos=args.demos, run_dir=out, iterations=args.iterations, minutes=args.minutes,
        resume=args.resume, env_config=env_config, stop=stop, eval_every=args.eval_every, evaluate=evaluate,
        init_from=args.init_from,
    )
  if stop:
    return _report_stop(args, summary, stop)
  if not _reports():
    return 0
  m, nan = summary["metrics"], float("nan")
  print(f"trained {summary['iterations']} iterations ({summary['env_steps']} env steps, "
        f"{summary['walltime_s']:.0f} s) -> {out}")
  print(f"  context reward {m.get('reward/reward_context', nan):.3f}, adversarial reward "
        f"{m.get('reward/adversarial', nan):.3f}, code perplexity {m.get('vq/perplexity', nan):.1f}")
  return 0


def _or_na(value: float | None, spec: str, unit: str = "") -> str:
  """``value`` formatted with ``spec`` and ``unit``, or ``n/a`` when it was not measured (None)."""
  return "n/a" if value is None else f"{value:{spec}}{unit}"


def _format_heights(per_target: dict) -> str:
  """'0.1 m -> 0.250 m, ...' for a target-height -> root-height map (None: every run fell)."""
  return ", ".join(f"{k} m -> {'fell' if v is None else f'{v:.3f} m'}" for k, v in per_target.items())


def _cmd_evaluate_gait(args: argparse.Namespace) -> int:
  from vqloco.training import gait_eval  # noqa: PLC0415

  stick_path = None if args.stick_path.lower() == "none" else args.stick_path
  config = gait_eval.GaitEvalConfig(seconds=args.seconds, switch_s=args.seconds / 2,
                                    settle_s=min(1.0, args.seconds / 4), episodes=args.episodes,
                                    stick_path=stick_path)
  settings = [r == "on" for r in args.randomization]
  result = gait_eval.evaluate_gait(args.run_dir, json_path=args.json, out_dir=args.out_dir, config=config,
                                   randomization=settings)
  blocks = [(f"randomized ({config.episodes} episodes)", result)] if result["meta"]["randomization"] \
      else [("nominal", result)]
  if "nominal" in result:
    blocks.append(("nominal", result["nominal"]))
  for label, block in blocks:
    slow = block["mean_velocity_tracking_reward_le_1_5"]
    print(f"{label}: velocity tracking reward {block['mean_velocity_tracking_reward']:.3f} over "
          f"{len(block['grid'])} cells ({_or_na(slow, '.3f')} at <= 1.5 m/s), context reward "
          f"{block['mean_context_reward']:.3f}, falls {block['fall_fraction']:.2f}")
    heights, apex = _format_heights(block["height"]), _format_heights(block["height_apex"])
    print(f"  root height per target: {heights}; apex {apex}; separated: {block['height_separated']}")
    switches = ", ".join(f"{k} {_or_na(v, '.2f', ' s')}" for k, v in block["switch_times"].items())
    print(f"  gait switches: {switches}")
    for name, stick in block.get("stick", {}).items():
      print(f"  stick {name}: speed error {_or_na(stick['speed_error_m_s'], '.2f', ' m/s')}, heading error "
            f"{_or_na(stick['heading_error_deg'], '.2f', ' deg')}, longest stall {stick['stalled_s']:.2f} s, "
            f"fell: {stick['fell']}")
  print(f"wrote {args.json}")
  return 0


def _cmd_compare_gait(args: argparse.Namespace) -> int:
  from vqloco.training import gait_eval  # noqa: PLC0415

  outputs.check_output_file(args.out, "--out", outputs.PLOT_SUFFIXES, inputs=args.eval_json)
  labels = args.labels or [Path(p).parent.name or str(p) for p in args.eval_json]
  if len(labels) != len(args.eval_json):
    raise ValueError(f"--labels: expected one label per JSON ({len(args.eval_json)}), got {len(labels)}")
  grids = {label: gait_eval.read_eval_grid(path) for label, path in zip(labels, args.eval_json)}
  out = gait_eval.plot_polar_grids(grids, args.out)
  for label, rows in grids.items():
    by_speed = gait_eval.mean_by_speed(rows)
    slow = [r["reward"] for r in rows if r["speed"] <= 1.5 + 1e-9]
    cells = " / ".join(f"{v:.3f}" for v in by_speed.values())
    print(f"{label}: mean {sum(r['reward'] for r in rows) / len(rows):.3f}, at <= 1.5 m/s "
          f"{sum(slow) / max(1, len(slow)):.3f}; per speed {' / '.join(f'{k:g}' for k in by_speed)} m/s: {cells}")
  print(f"wrote {out}")
  return 0


def _cmd_stick(args: argparse.Namespace) -> int:
  from vqloco.commands import stick_rollout  # noqa: PLC0415

  info = stick_rollout.run_stick(args.run_dir, args.path, args.out, seed=args.seed, force=args.force)
  print(f"{info['steps']} steps, {stick_rollout.fall_text(info['fell_at_s'])}, speed error "
        f"{_or_na(info['speed_error_m_s'], '.3f', ' m/s')}, "
        f"heading error {_or_na(info['heading_error_deg'], '.3f', ' deg')}, longest stall {info['stalled_s']:.2f} s -> "
        f"{info['csv']}, {info['png']}, {info['summary']}")
  return 0


def _report_stop(args: argparse.Namespace, summary: dict, stop: interrupt.StopRequest) -> int:
  """The one line of a training run stopped by a signal; returns the shell's status for it (130 / 143)."""
  print(f"vqloco {args.command}: stopped by {stop.name} after iteration {summary['iterations']}: saved checkpoint "
        f"{summary['checkpoint_step']} and summary.json in {summary['run_dir']}; continue with --resume",
        file=sys.stderr)
  return interrupt.exit_code(stop.signum)


def _add_force(parser: argparse.ArgumentParser, what: str) -> None:
  parser.add_argument("--force", action="store_true", help=f"accept {what} (see vqloco.validate)")


def _add_gait_commands(sub) -> None:
  rec = sub.add_parser("record-demos", help="record (s^p, a) pairs of a stage-1 tracker for stage 2")
  rec.add_argument("stage1_run", help="stage-1 run directory")
  rec.add_argument("--out", required=True, help="demos .npz to write")
  rec.add_argument("--seconds-per-clip", type=float, default=10.0)
  rec.add_argument("--episodes-per-clip", type=int, default=1)
  rec.add_argument("--starts-per-clip", type=int, default=1,
                   help="start times per clip, spread evenly over it (1: the first frame only)")
  rec.add_argument("--randomization", action="store_true", help="domain randomization and pushes on")
  rec.add_argument("--seed", type=int, default=0)
  rec.set_defaults(func=_cmd_record_demos)

  train = sub.add_parser("train-gait", help="train the stage-2 gait-activation policy")
  train.add_argument("--stage1", required=True, help="stage-1 run directory (decoder and codebook frozen)")
  train.add_argument("--demos", required=True, help="demos .npz of record-demos")
  train.add_argument("--out", required=True, help="run directory")
  train.add_argument("--config", default=None, help="JSON or TOML (GaitTrainConfig sections, optional 'env')")
  train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a key (num_envs=64, amp.scale_adversarial=0.5, env.max_episode_steps=200)")
  budget = train.add_mutually_exclusive_group()
  budget.add_argument("--minutes", type=float, default=None, help="wall-time budget")
  budget.add_argument("--iterations", type=int, default=None, help="total iterations (default ppo.num_iterations)")
  train.add_argument("--resume", action="store_true", help="continue the run in --out")
  train.add_argument("--eval-every", type=int, default=0, metavar="N",
                     help="evaluate every N iterations under the protocol's randomization (Fig. 9 grid every "
                          "45 deg, heights, switches, the stick square), logged as eval/* (default 0: never)")
  train.add_argument("--eval-episodes", type=int, default=2, metavar="E",
                     help="randomized episodes per command of the periodic evaluation (default 2)")
  train.add_argument("--init-from", default=None, metavar="RUN_DIR",
                     help="start a new run from another stage-2 run's latest checkpoint over the same stage 1 "
                          "(learner, discriminator, iteration; fresh envs): branch an A/B")
  train.set_defaults(func=_cmd_train_gait)

  ev = sub.add_parser("evaluate-gait", help="Fig. 9 velocity-tracking grid, heights and gait-switch times")
  ev.add_argument("run_dir", help="run directory of train-gait or pretrained:NAME")
  ev.add_argument("--json", required=True, help="JSON file to write")
  ev.add_argument("--out-dir", default=None, help="folder for grid.csv and the polar PNG")
  ev.add_argument("--seconds", type=float, default=5.0, help="horizon of every run (target switch at half)")
  ev.add_argument("--randomization", nargs="+", choices=["on", "off"], default=["on", "off"],
                  help="on: the protocol's randomization, the paper's whatever the run trained with (the "
                  "headline), off: nominal (default: both)")
  ev.add_argument("--episodes", type=int, default=4, help="randomized episodes per command (default 4)")
  ev.add_argument("--stick-path", default="square", help="scripted stick path run inside the evaluation "
                  "(square|stop_and_sit|run|jump, or none)")
  ev.set_defaults(func=_cmd_evaluate_gait)

  cmp = sub.add_parser("compare-gait", help="Fig. 9 polar maps of several evaluate-gait JSONs side by side")
  cmp.add_argument("eval_json", nargs="+", help="evaluate-gait JSON files (e.g. the Δq̇ and Δq policies)")
  cmp.add_argument("--labels", nargs="+", default=None, help="one panel title per JSON (default: its folder)")
  cmp.add_argument("--out", required=True, help="PNG to write")
  cmp.set_defaults(func=_cmd_compare_gait)

  stick = sub.add_parser("stick", help="follow a stick command; plots commanded vs achieved")
  stick.add_argument("run_dir", help="run directory of train-gait or pretrained:NAME")
  stick.add_argument("--path", required=True, help="square | stop_sit | run | jump | marker file (.csv/.npy/.npz)")
  stick.add_argument("--out", required=True, help="folder for stick_rollout.csv / .png")
  stick.add_argument("--seed", type=int, default=0)
  _add_force(stick, "a marker file whose time stamps, speeds or heights look like other units")
  stick.set_defaults(func=_cmd_stick)


def _robot_names() -> tuple[str, ...]:
  from vqloco import robots  # noqa: PLC0415

  return tuple(robots.REGISTRY)


def _add_robot_argument(parser: argparse.ArgumentParser, what: str) -> None:
  from vqloco import robots  # noqa: PLC0415

  parser.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=sorted(robots.REGISTRY),
                      help=f"{what} (vqloco.robots; default {robots.DEFAULT_ROBOT})")


class _Parser(argparse.ArgumentParser):
  """argparse with a one-line usage error (``vqloco COMMAND: error: ... (see --help)``, exit status 2)."""

  def error(self, message: str):
    self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# ------------------------------------------------------------------------------ deployment (export, sim2sim)


def _cmd_export(args: argparse.Namespace) -> int:
  from vqloco import export  # noqa: PLC0415

  info = export.export_policy(args.target, args.out, stage=args.stage)
  check = info["check"]
  print(f"exported the stage-{info['stage']} policy of {info['run_dir']} (checkpoint {info['step']}) -> "
        f"{info['out_dir']}: {', '.join(info['files'])}")
  print(f"  agreement with JAX on {check['samples']} observations: NumPy max |Δaction| "
        f"{check['numpy_max_abs_action_error']:.1e} (codes {check['numpy_code_agreement']:.3f}), ONNX Runtime "
        f"{check['onnxruntime_max_abs_action_error']:.1e} (codes {check['onnxruntime_code_agreement']:.3f})")
  return 0


def _print_sim2sim(result: dict) -> None:
  if "clips" in result:
    print(f"{'clip':28s} {'gait':>5s} {'return native/mjx':>18s} {'success native/mjx':>19s} {'joint rmse':>12s}")
    for name, row in result["clips"].items():
      n, m = row["native"], row.get("mjx", {})
      fmt = lambda key, x: f"{x.get(key, float('nan')):.3f}"  # noqa: E731
      print(f"{name[:28]:28s} {row['gait']:>5s} {fmt('normalized_return', n):>8s} / {fmt('normalized_return', m):5s}"
            f" {fmt('success_rate', n):>9s} / {fmt('success_rate', m):5s} {fmt('joint_rmse_rad', n):>6s} / "
            f"{fmt('joint_rmse_rad', m)}")
    for gait, entry in result["per_gait"].items():
      print(f"  {gait:6s} normalized return native {entry['native_normalized_return']:.3f}"
            + (f", MJX {entry['mjx_normalized_return']:.3f}, gap {entry['gap_normalized_return']:+.3f}"
               if "mjx_normalized_return" in entry else ""))
    return
  for side in ("native", "mjx"):
    if side in result:
      shown = {k: v for k, v in result[side].items() if isinstance(v, (int, float)) or v is None}
      print(f"{side}: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in shown.items()))


def _cmd_sim2sim(args: argparse.Namespace) -> int:
  from vqloco.sim2sim import compare, native  # noqa: PLC0415

  config = native.NativeConfig(
      physics=args.physics, latency_s=args.latency_ms / 1000.0, obs_noise=args.obs_noise,
      torque_speed_limit=args.torque_speed_limit, randomization=args.randomization, friction=args.friction,
      threads=args.threads, seed=args.seed)
  result = compare.run_sim2sim(args.export_dir, clips=args.clip, stick=args.stick, config=config,
                               episodes=args.episodes, backend=args.backend, with_mjx=not args.no_mjx,
                               run_dir=args.run, json_path=args.json)
  _print_sim2sim(result)
  print(f"wrote {args.json}")
  return 0


def _cmd_play(args: argparse.Namespace) -> int:
  from vqloco import play  # noqa: PLC0415

  info = play.run_play(args.target, port=args.port, host=args.host, stage=1 if args.stage1 else 2, clip=args.clip,
                       seconds=args.seconds, record_dir=args.record_dir, friction=args.friction)
  print(f"played {info['steps']} control steps ({info['control_hz']:.1f} Hz at the end, "
        f"{info['cpu_ms_per_step']:.1f} ms CPU per step)")
  return 0


def _add_deploy_commands(sub) -> None:
  exp = sub.add_parser("export", help="a trained policy as policy.onnx + policy.npz + policy.json (no JAX needed)")
  exp.add_argument("target", help="run directory (stage 1 or 2) or pretrained:NAME")
  exp.add_argument("--out", required=True, help="folder to write (new, empty or a previous export)")
  exp.add_argument("--stage", type=int, choices=[1, 2], default=1,
                   help="with pretrained:NAME, which shipped policy (1: the tracker, 2: the gait policy)")
  exp.set_defaults(func=_cmd_export)

  s2s = sub.add_parser("sim2sim", help="an exported policy in native MuJoCo next to its MJX numbers")
  s2s.add_argument("export_dir", help="folder written by vqloco export")
  task = s2s.add_mutually_exclusive_group()
  task.add_argument("--clip", nargs="+", default=None, help="stage 1: clip names (default: every clip)")
  task.add_argument("--stick", default=None, help="stage 2: square|stop_sit|run|jump|marker file (default: "
                    "the Fig. 9 grid of evaluate-gait)")
  s2s.add_argument("--json", required=True, help="JSON file to write")
  s2s.add_argument("--latency-ms", type=float, default=0.0, help="action latency, ms (0-100)")
  s2s.add_argument("--obs-noise", type=float, default=0.0, help="observation noise scale (1: legged_gym's)")
  s2s.add_argument("--torque-speed-limit", action="store_true", help="motor torque-speed curve on")
  s2s.add_argument("--randomization", action="store_true",
                   help="the paper's friction, torque-limit and push randomization (both sides)")
  s2s.add_argument("--friction", type=float, default=None, help="fixed floor friction (both sides)")
  s2s.add_argument("--episodes", type=int, default=4, help="episodes per clip with --randomization")
  s2s.add_argument("--physics", choices=["native", "training"], default="native",
                   help="native: all collisions, default solver, 1 ms; training: the MJCF's MJX settings")
  s2s.add_argument("--backend", choices=["numpy", "onnx"], default="numpy", help="policy runtime")
  s2s.add_argument("--no-mjx", action="store_true", help="skip the MJX side")
  s2s.add_argument("--run", default=None, help="the source run (default: policy.json's source.run_dir)")
  s2s.add_argument("--threads", type=int, default=2, help="mujoco.batch threads")
  s2s.add_argument("--seed", type=int, default=0)
  s2s.set_defaults(func=_cmd_sim2sim)

  play = sub.add_parser("play", help="steer the robot live in a browser (stick marker, keys, buttons)")
  play.add_argument("target", nargs="?", default="pretrained:max",
                    help="stage-2 run, export folder or pretrained:NAME (default pretrained:max)")
  play.add_argument("--port", type=int, default=8080)
  play.add_argument("--host", default="127.0.0.1", help="address to serve on (0.0.0.0: every interface)")
  play.add_argument("--stage1", action="store_true", help="play the stage-1 tracker on its clips (ghost, clip picker)")
  play.add_argument("--clip", default=None, help="with --stage1: the first clip")
  play.add_argument("--friction", type=float, default=1.0, help="initial floor friction")
  play.add_argument("--record-dir", default="vqloco_play", help="where Record writes its CSV (and video)")
  play.add_argument("--seconds", type=float, default=None, help="stop after this many seconds (default: Ctrl+C)")
  play.set_defaults(func=_cmd_play)


def _cmd_launch(args: argparse.Namespace) -> int:
  from vqloco import launch  # noqa: PLC0415

  command = args.launched[1:] if args.launched[:1] == ["--"] else args.launched
  return launch.launch_command(command, args.processes, args.port, pin=not args.no_pin)


def _add_launch_command(sub) -> None:
  launch = sub.add_parser("launch", help="run a command as N local processes of one multi-process JAX run",
                          description="Starts N processes of 'vqloco COMMAND ...' joined by jax.distributed "
                          "(coordinator on 127.0.0.1, CPU collectives through Gloo); output lines are prefixed "
                          "[i]; when one process fails the others are stopped. Across hosts set "
                          "VQLOCO_COORDINATOR, VQLOCO_NUM_PROCESSES and VQLOCO_PROCESS_ID instead (README).")
  launch.add_argument("--processes", type=int, required=True, metavar="N", help="processes to start")
  launch.add_argument("--port", type=int, default=None, help="the coordinator's port (default: a free one)")
  launch.add_argument("--no-pin", action="store_true",
                      help="do not pin each process to its share of the CPUs (default: pinned when there are at "
                           "least N CPUs)")
  launch.add_argument("launched", nargs=argparse.REMAINDER, metavar="-- COMMAND ...",
                      help="the vqloco command every process runs, after '--'")
  launch.set_defaults(func=_cmd_launch)


def build_parser() -> argparse.ArgumentParser:
  parser = _Parser(prog="vqloco", description="Highly dynamic quadruped behaviours from dog mocap.")
  parser.add_argument("--debug", action="store_true",
                      help="show the Python traceback of an unexpected error instead of one line")
  parser.add_argument("--cpu-devices", type=int, default=None, metavar="N",
                      help="split training over N forced XLA-CPU devices (2 keeps both cores of a 2-core "
                           "machine busy; same as VQLOCO_CPU_DEVICES=N)")
  sub = parser.add_subparsers(dest="command", required=True)

  demo = sub.add_parser("demo", help="the end-to-end story on built-in data (stage 1, demos, stage 2, stick)")
  demo.add_argument("--out", default="vqloco_demo", help="output folder")
  demo.add_argument("--minutes", type=float, default=10.0, help="total budget (training gets 60 %%)")
  demo.add_argument("--stand", action="store_true", help="only the quick MJX PD-stance check")
  demo.add_argument("--num-envs", type=int, default=64, help="--stand: batch")
  demo.add_argument("--seconds", type=float, default=2.0, help="--stand: simulated seconds")
  demo.add_argument("--seed", type=int, default=0)
  _add_robot_argument(demo, "--stand: the robot")
  demo.set_defaults(func=_cmd_demo)

  motions = sub.add_parser("motions", help="inspect motion clips and libraries")
  motions_sub = motions.add_subparsers(dest="motions_command", required=True)
  info = motions_sub.add_parser("info", help="per-clip duration, fps, speed/height ranges, gait minutes")
  info.add_argument("paths", nargs="+",
                    help="clip files (.json/.txt Max format, .npz) or folders, 'builtin' or 'builtin:PATTERN,...'")
  info.add_argument("--plot", default=None, help="write a minutes-per-gait bar chart (paper Fig. 2)")
  _add_robot_argument(info, "the robot the built-in clips are retargeted to")
  _add_force(info, "clips whose frame rate, joint angles or root motion look implausible")
  info.set_defaults(func=_cmd_motions_info)
  plot = motions_sub.add_parser("plot", help="source toes vs robot feet and joint curves of one clip")
  plot.add_argument("library", help="clip/library .npz, 'builtin' or 'builtin:PATTERN,...'")
  plot.add_argument("--clip", required=True, help="clip name")
  plot.add_argument("--out", required=True, help="PNG to write")
  _add_robot_argument(plot, "the robot the built-in clips are retargeted to")
  plot.set_defaults(func=_cmd_motions_plot)

  retarget = sub.add_parser("retarget", help="retarget animal keypoint files to robot clips")
  retarget.add_argument("inputs", nargs="+", help="keypoint files (dog_mocap *_joint_pos.txt or keypoint .npz)")
  retarget.add_argument("--out", required=True, help="clip library .npz to write")
  retarget.add_argument("--report", default=None, help="quality report JSON to write")
  retarget.add_argument("--format", default=None, choices=["dog_mocap", "npz"], help="input format (default: detect)")
  _add_robot_argument(retarget, "the robot to retarget to")
  _add_force(retarget, "keypoints whose frame rate or scale (leg length) look implausible")
  retarget.set_defaults(func=_cmd_retarget)

  train = sub.add_parser("train-imitation", help="train the stage-1 VQ imitation policy")
  train.add_argument("--config", default=None,
                     help="JSON or TOML config (TrainConfig sections, optional 'env')")
  train.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override a config key (num_envs=64, vq.beta=0.5, env.action_scale=0.5); "
                     "repeatable")
  train.add_argument("--out", required=True, help="run directory")
  train.add_argument("--clips", nargs="+", default=None,
                     help="'builtin' (default), 'builtin:walk_*,trot_*', clip files (.npz, Max .txt) "
                     "or folders")
  budget = train.add_mutually_exclusive_group()
  budget.add_argument("--minutes", type=float, default=None, help="wall-time budget")
  budget.add_argument("--iterations", type=int, default=None,
                      help="total iterations (default ppo.num_iterations)")
  train.add_argument("--resume", action="store_true",
                     help="continue the run in --out from its latest checkpoint")
  train.add_argument("--eval-every", type=int, default=None,
                     help="iterations between evaluations (default checkpoint_every)")
  train.add_argument("--robot", default=None, choices=sorted(_robot_names()),
                     help="the robot (default: the config's, else max); its gains and torque limits are the env "
                          "defaults and the built-in clips are retargeted to it")
  train.add_argument("--eval-randomized-episodes", type=int, default=0, metavar="N",
                     help="also evaluate under the evaluation protocol's randomization (the paper's ranges) "
                          "with N episodes per clip at every evaluation, logged as eval_randomized/* "
                          "(default 0: only the nominal eval/*)")
  train.add_argument("--init-from", default=None, metavar="RUN_DIR",
                     help="start a new run from another run's latest checkpoint (learner, sampler scores, "
                          "iteration; fresh envs): continue on another batch size / device, or branch an A/B")
  train.add_argument("--eval-clips", nargs="+", default=None, metavar="CLIPS",
                     help="evaluate on these clips instead of the training clips (as --clips; saved in the run "
                          "and reused on --resume), e.g. an A/B of training data ranked on the same motions")
  _add_force(train, "clips whose frame rate, joint angles or root motion look implausible")
  train.set_defaults(func=_cmd_train_imitation)

  evaluate = sub.add_parser("evaluate-imitation", help="evaluate a stage-1 run on every clip")
  evaluate.add_argument("run_dir", help="run directory of train-imitation")
  evaluate.add_argument("--json", required=True, help="JSON file to write")
  evaluate.add_argument("--clips", nargs="+", default=None, help="clips to evaluate (default: the run's own)")
  evaluate.add_argument("--episodes", type=int, default=4, help="episodes per clip with randomization on")
  evaluate.add_argument("--randomization", nargs="+", choices=["on", "off"], default=["on", "off"])
  evaluate.add_argument("--friction", type=float, default=None,
                        help="floor friction for every episode (default: randomized when on, the MJCF floor value "
                             "(1.0) when off; the default training range is U(0.9, 2.0))")
  _add_force(evaluate, "--clips whose frame rate, joint angles or root motion look implausible")
  evaluate.set_defaults(func=_cmd_evaluate_imitation)

  rend = sub.add_parser("render", help="video of a stage-1 policy (dark) against its reference (ghost)")
  rend.add_argument("run_dir", help="run directory of train-imitation")
  rend.add_argument("--clip", required=True, help="name of one of the run's clips")
  rend.add_argument("--out", required=True, help="video to write (.mp4 or .gif)")
  rend.add_argument("--seconds", type=float, default=3.0, help="video length (at most the clip's)")
  rend.add_argument("--gif", action="store_true", help="also write a GIF beside the .mp4")
  rend.add_argument("--width", type=int, default=640)
  rend.add_argument("--height", type=int, default=480)
  rend.add_argument("--ghost", choices=["overlay", "beside"], default="overlay",
                    help="reference ghost on the robot or beside it")
  rend.add_argument("--follow", choices=["robot", "reference", "both"], default="robot",
                    help="what the camera follows")
  rend.add_argument("--early-termination", action="store_true",
                    help="stop at the env's early termination (default: show falls too)")
  rend.add_argument("--no-shadows", action="store_true", help="faster software rendering")
  rend.set_defaults(func=_cmd_render)
  _add_gait_commands(sub)
  _add_deploy_commands(sub)
  _add_launch_command(sub)
  return parser


# Errors a command raises for bad input or a failing file system: their message is the whole story.
EXPECTED_ERRORS = (OSError, ValueError, RuntimeError)
_INPUT_ARGS = ("paths", "inputs", "library", "eval_json", "run_dir", "stage1_run", "stage1", "demos", "path",
               "config", "clips", "out", "json", "report", "plot")
_FLAG_INPUTS = ("stage1", "demos", "path", "config", "clips", "out", "json", "report", "plot")  # --NAME VALUE
MAX_MESSAGE = 600  # characters of an error message shown on its one line


def _one_line(text: str) -> str:
  text = " ".join(str(text).split())
  return text if len(text) <= MAX_MESSAGE else text[: MAX_MESSAGE - 3] + "..."


def _command_name(args: argparse.Namespace) -> str:
  sub = getattr(args, "motions_command", None)
  return f"{args.command} {sub}" if sub else args.command


def _inputs(args: argparse.Namespace) -> str:
  """The command's inputs and output, as a short text for the one-line error."""
  parts = []
  for name in _INPUT_ARGS:
    value = getattr(args, name, None)
    if value in (None, [], ""):
      continue
    text = " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)
    parts.append(f"--{name.replace('_', '-')} {text}" if name in _FLAG_INPUTS else text)
  return _one_line(", ".join(parts))[:200] or "none"


def _interrupted(args: argparse.Namespace, err: KeyboardInterrupt) -> int:
  """The one line of a command stopped at once by a signal; returns 130 / 143."""
  signum = getattr(err, "signum", signal.SIGINT)
  note = "temporary files were removed; files already written are complete"
  if args.command in ("train-imitation", "train-gait"):
    note = f"{args.out} continues from its last checkpoint with --resume"
  print(f"vqloco {_command_name(args)}: stopped at once by {interrupt.signal_name(signum)}; {note}", file=sys.stderr)
  return interrupt.exit_code(signum)


def main(argv: list[str] | None = None) -> int:
  """Runs one command; returns its exit status. In a multi-process run (vqloco.distributed) the process ends
  here: a failing one at once with its status (JAX's exit would wait for the other processes, which wait in
  turn for this one inside a collective), a successful one after every process finished its command (JAX's
  own exit barrier timed out behind process 0's leftover threads)."""
  from vqloco import distributed  # noqa: PLC0415

  try:
    code = _run(argv)
  except BaseException:
    if distributed.joined():
      traceback.print_exc()
      distributed.exit_now(1)
    raise
  if distributed.joined():
    if code == 0:
      distributed.leave()
    distributed.exit_now(code)
  return code


def _run(argv: list[str] | None) -> int:
  try:
    args = build_parser().parse_args(argv)
  except KeyboardInterrupt:
    from vqloco import _runtime  # noqa: PLC0415

    print(_runtime.INTERRUPTED_WHILE_STARTING, file=sys.stderr)
    return interrupt.exit_code(signal.SIGINT)
  name = _command_name(args)
  try:
    with interrupt.signals_raise():
      if args.cpu_devices is not None:
        from vqloco import _runtime  # noqa: PLC0415

        _runtime.set_cpu_devices(args.cpu_devices)
      if args.command != "launch":  # a launched process joins its run before the first JAX computation
        from vqloco import distributed  # noqa: PLC0415

        distributed.initialize_from_env()
      return int(args.func(args) or 0)
  except KeyboardInterrupt as err:
    return _interrupted(args, err)
  except EXPECTED_ERRORS as err:
    if args.debug:
      raise
    print(f"vqloco {name}: error: {_one_line(err) or type(err).__name__}", file=sys.stderr)
    return 2
  except Exception as err:  # noqa: BLE001  (any other exception is a bug: one line, the traceback on --debug)
    if args.debug:
      raise
    text = _one_line(err)
    print(f"vqloco {name}: unexpected {type(err).__name__}{': ' + text if text else ''} (input: {_inputs(args)}); "
          "rerun with --debug for the traceback", file=sys.stderr)
    return 1
  finally:
    from vqloco import _runtime  # noqa: PLC0415

    if _runtime.started_as_cli():  # the command is over: a signal while the process exits keeps its status
      interrupt.ignore_stop_signals()


if __name__ == "__main__":
  sys.exit(main())
