"""``vqloco demo``: the whole story on built-in data, in about ``minutes`` of wall time on a 2-core CPU.

1. the built-in motion library (procedural dog keypoints retargeted to the robot, cached after the first use);
2. stage 1: a short motion-imitation run with the bundled CPU config (``vqloco/configs/stage1_cpu.toml``),
   then its evaluation on every clip (randomization off) and a video of the policy against its reference;
3. the stage-1 tracker's (s^p, a) pairs recorded for the discriminator;
4. stage 2: a short gait-activation run over the frozen decoder and codebook, then the paper's Fig. 9 grid,
   the root height per height target and the gait-switch times;
5. a scripted stick path (walk a square) followed by the stage-2 policy, commanded vs achieved plots;
6. what the shipped skills (``pretrained:max``, vqloco.pretrained) do: videos of the sprint and a jump
   against their reference ghosts, and their recorded evaluation table (the evaluation protocol's
   randomized and nominal blocks per gait class), so a new user sees the trained behaviours in minutes;
7. ``summary.json`` and ``summary.md`` with the numbers, and where every file is.

The training budgets are fractions of ``minutes`` (:class:`StoryConfig`); compilation, evaluation, recording
and rendering take the rest. Short budgets learn little: the summary states what was measured, not a claim.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any, Callable

from vqloco import fileio
from vqloco.validate import outputs


@dataclasses.dataclass(frozen=True)
class StoryConfig:
  """Settings of the end-to-end demo.

  Attributes:
    out_dir: output folder (created; an existing demo there is replaced stage by stage).
    minutes: total wall-time budget, min.
    stage1_fraction, stage2_fraction: shares of ``minutes`` spent training stage 1 and stage 2.
    clips: stage-1 clips (``builtin`` or ``builtin:PATTERN,...``).
    stage1_overrides, stage2_overrides: ``key=value`` overrides of the two training configs.
    stick_path: the scripted stick path (vqloco.commands.stick.SCRIPTED_PATHS).
    video_clip: clip of the stage-1 video; video_seconds its length, s (0: no video).
    shipped: the shipped skill set shown at the end (vqloco.pretrained; None: skip that step).
    shipped_clips: (clip, seconds) of the shipped skills' videos.
    seed: master seed of both stages.
  """

  out_dir: str = "vqloco_demo"
  minutes: float = 10.0
  stage1_fraction: float = 0.35
  stage2_fraction: float = 0.25
  clips: str = "builtin"
  stage1_overrides: tuple[str, ...] = ("checkpoint_every=20",)
  stage2_overrides: tuple[str, ...] = ("num_envs=128", "checkpoint_every=20")
  stick_path: str = "square"
  video_clip: str = "trot_straight"
  video_seconds: float = 3.0
  shipped: str | None = "max"
  shipped_clips: tuple[tuple[str, float], ...] = (("sprint_turns", 8.0), ("jump_standing", 6.0))
  seed: int = 0

  def __post_init__(self):
    if not self.minutes > 0:
      raise ValueError(f"StoryConfig.minutes must be > 0, got {self.minutes!r}")
    for name in ("stage1_fraction", "stage2_fraction"):
      if not 0 < getattr(self, name) < 1:
        raise ValueError(f"StoryConfig.{name} must be in (0, 1), got {getattr(self, name)!r}")
    if self.stage1_fraction + self.stage2_fraction >= 1:
      raise ValueError("StoryConfig: stage1_fraction + stage2_fraction must leave time for the rest (< 1)")


def _stage1(config: StoryConfig, out: Path, say: Callable[[str], None]) -> dict[str, Any]:
  from vqloco.training import evaluate, imitation  # noqa: PLC0415

  train, env = imitation.load_configs("stage1_cpu", [f"seed={config.seed}", *config.stage1_overrides])
  minutes = config.minutes * config.stage1_fraction
  say(f"stage 1: training on '{config.clips}' for {minutes:.1f} min ({train.ppo.num_envs} envs)")
  summary = imitation.train_imitation(train, clips=config.clips, run_dir=out / "stage1", minutes=minutes,
                                      env_config=env, eval_every=0, progress=False)
  result = evaluate.evaluate_imitation(out / "stage1", randomization=(False,),
                                       json_path=out / "stage1_eval.json")
  clips = result["meta"]["clips"]
  codes = {g: u for c in clips for g, u in result[c].get("codebook", {}).items()}
  say(f"stage 1: {summary['iterations']} iterations, {summary['env_steps']:,} env steps; mean normalized "
      f"return {result['mean_normalized_return']:.3f}, success {result['mean_success_rate']:.2f}")
  return {
      "run_dir": str(out / "stage1"), "iterations": summary["iterations"], "env_steps": summary["env_steps"],
      "train_walltime_s": summary["walltime_s"],
      "mean_normalized_return": result["mean_normalized_return"],
      "mean_success_rate": result["mean_success_rate"],
      "per_clip": {c: {k: result[c][k] for k in ("gait", "normalized_return", "success_rate",
                                                  "joint_rmse_rad", "root_pos_error_m")} for c in clips},
      "perplexity": summary["metrics"].get("vq/perplexity"), "gaits_with_codes": sorted(codes),
  }


def _video(config: StoryConfig, out: Path, say: Callable[[str], None]) -> str | None:
  if config.video_seconds <= 0:
    return None
  from vqloco import render  # noqa: PLC0415

  reason = render.check_rendering()
  if reason is not None:
    say(f"video skipped: {reason}")
    return None
  path = out / f"stage1_{config.video_clip}.mp4"
  render.render_imitation(out / "stage1", config.video_clip, path, config.video_seconds, width=480,
                          height=360)
  say(f"video: {path}")
  return str(path)


def _stage2(config: StoryConfig, out: Path, say: Callable[[str], None]) -> dict[str, Any]:
  from vqloco.training import demo_pairs as demos, gait, gait_config, gait_eval, policy_io  # noqa: PLC0415

  recorded = demos.record_demos(out / "stage1", out / "demos.npz", seconds_per_clip=5.0, seed=config.seed)
  say(f"demos: {recorded['pairs']:,} (s^p, a) pairs of the stage-1 tracker -> {recorded['path']}")
  stage1_env = policy_io.load_run_config(out / "stage1").env
  train, env = gait_config.load_gait_configs(None, [f"seed={config.seed}", *config.stage2_overrides],
                                             stage1_env)
  minutes = config.minutes * config.stage2_fraction
  say(f"stage 2: training the context encoder for {minutes:.1f} min ({train.ppo.num_envs} envs)")
  summary = gait.train_gait_activation(train, out / "stage1", demos=out / "demos.npz", run_dir=out / "stage2",
                                       minutes=minutes, env_config=env, progress=False)
  ev = gait_eval.evaluate_gait(out / "stage2", json_path=out / "gait_eval.json", out_dir=out,
                               config=gait_eval.GaitEvalConfig(seconds=3.0, switch_s=1.5, settle_s=1.0))
  say(f"stage 2: {summary['iterations']} iterations; mean context reward over the Fig. 9 grid "
      f"{ev['mean_context_reward']:.3f}; root height per target "
      + ", ".join(f"{k} m -> {v:.3f} m" for k, v in ev["height"].items()))
  return {
      "run_dir": str(out / "stage2"), "iterations": summary["iterations"], "env_steps": summary["env_steps"],
      "train_walltime_s": summary["walltime_s"], "demo_pairs": recorded["pairs"],
      "mean_context_reward": ev["mean_context_reward"], "height": ev["height"],
      "switch_times": ev.get("switch_times"),
  }


def _shipped(config: StoryConfig, out: Path, say: Callable[[str], None]) -> dict[str, Any] | None:
  """Videos of the shipped skills on ``config.shipped_clips`` and their recorded evaluation."""
  from vqloco import pretrained, render  # noqa: PLC0415

  if config.shipped is None:
    return None
  if config.shipped not in pretrained.names():
    say(f"shipped skills: none named {config.shipped!r} in this install ({pretrained.names()})")
    return None
  record = pretrained.read_record(config.shipped)
  spec = f"pretrained:{config.shipped}"
  videos = []
  reason = render.check_rendering()
  if reason is not None:
    say(f"shipped-skill videos skipped: {reason}")
  else:
    for clip, seconds in config.shipped_clips:
      path = out / f"shipped_{clip}.mp4"
      info = render.render_imitation(spec, clip, path, seconds, gif=True, width=480, height=360)
      videos += [str(p) for p in info["paths"]]
      say(f"shipped skills on {clip}: {path} ({info['seconds']:.1f} s, "
          f"{'fell' if info['ended'] else 'kept up'}, joint RMSE {info['joint_rmse_rad']:.3f} rad)")
  evaluation = record.get("evaluation", {})
  prov = record.get("provenance", {})
  block = evaluation.get("randomized", {})
  say(f"shipped skills {spec} ({prov.get('iteration', '?')} iterations, "
      f"{prov.get('env_steps', 0) / 1e6:.1f} M env steps): randomized normalized return "
      + ", ".join(f"{g} {v['normalized_return']:.2f}" for g, v in block.get("by_gait", {}).items()))
  return {"name": config.shipped, "provenance": prov, "videos": videos,
          "randomized": block, "nominal": evaluation.get("nominal", {}),
          "jump_apex_error_m": evaluation.get("jump_apex_error_m")}


def _shipped_markdown(shipped: dict[str, Any] | None) -> list[str]:
  if not shipped:
    return []
  prov = shipped["provenance"]
  lines = [f"**Shipped skills** (`pretrained:{shipped['name']}`, iteration {prov.get('iteration', '?')}, "
           f"{prov.get('env_steps', 0) / 1e6:.1f} M env steps): the evaluation protocol recorded at shipping "
           "(randomized: the paper's friction / torque-limit / push ranges, 4 episodes per clip; nominal: the "
           "MJCF floor).", "",
           "| gait class | clips | randomized return | randomized success | nominal return | nominal success |",
           "| --- | --- | --- | --- | --- | --- |"]
  for gait, row in shipped["randomized"].get("by_gait", {}).items():
    nominal = shipped["nominal"].get("by_gait", {}).get(gait, {})
    lines.append(f"| {gait} | {row['clips']} | {row['normalized_return']:.3f} | {row['success_rate']:.2f} | "
                 f"{_number(nominal.get('normalized_return'))} | {_number(nominal.get('success_rate'))} |")
  lines += ["", f"Jump apex error: {_number(shipped['jump_apex_error_m'])} m. Videos: "
            + ", ".join(f"`{Path(v).name}`" for v in shipped["videos"]), ""]
  return lines


def _number(value: Any) -> str:
  """``value`` to 3 decimals, or "none" where there is no value."""
  return "none" if value is None else f"{float(value):.3f}"


def _markdown(summary: dict[str, Any]) -> str:
  from vqloco.commands import stick_rollout  # noqa: PLC0415
  s1, s2, stick = summary["stage1"], summary["stage2"], summary["stick"]
  lines = [
      "# vqloco demo", "", f"Budget {summary['minutes']:g} min; took {summary['walltime_s'] / 60:.1f} min.", "",
      f"**Stage 1** ({s1['iterations']} iterations, {s1['env_steps']:,} env steps): mean normalized imitation "
      f"return {s1['mean_normalized_return']:.3f}, success rate {s1['mean_success_rate']:.2f} "
      f"(randomization off); codebook perplexity {_number(s1['perplexity'])}.", "",
      "| clip | gait | return | success | joint RMSE rad | root error m |", "| --- | --- | --- | --- | --- | --- |",
  ]
  for name, c in s1["per_clip"].items():
    lines.append(f"| {name} | {c['gait']} | {c['normalized_return']:.3f} | {c['success_rate']:.2f} | "
                 f"{c['joint_rmse_rad']:.3f} | {c['root_pos_error_m']:.3f} |")
  lines += [
      "", f"**Stage 2** ({s2['iterations']} iterations): mean context reward over the Fig. 9 grid "
      f"{s2['mean_context_reward']:.3f}; root height per target: "
      + ", ".join(f"{k} m -> {v:.3f} m" for k, v in s2["height"].items()) + ".", "",
      f"**Stick** ({summary['stick_path']}): {stick['steps']} steps, {stick_rollout.fall_text(stick['fell_at_s'])}, "
      f"mean speed error {_number(stick['mean_speed_error'])} m/s, mean height error "
      f"{_number(stick['mean_height_error'])} m.", "",
  ]
  lines += _shipped_markdown(summary.get("shipped"))
  lines += ["Files: " + ", ".join(f"`{f}`" for f in summary["files"]), ""]
  return "\n".join(lines)


DEMO_MARKER = ".vqloco_demo"  # written first into a demo's folder: only such a folder is replaced


def check_demo_folder(out_dir: str | Path) -> Path:
  """``out_dir`` if the demo may write there: a new or empty folder, or an earlier demo's (it holds
  :data:`DEMO_MARKER` or a demo's ``summary.md``). The demo replaces its ``stage1/`` and ``stage2/`` runs, so
  any other folder is refused rather than have a user's runs of those names deleted.

  Raises:
    NotADirectoryError / PermissionError: not a folder, or not writable. FileExistsError: a folder holding
      other files.
  """
  out = outputs.check_output_folder(out_dir, "--out")
  if out.is_dir() and any(out.iterdir()) and not ((out / DEMO_MARKER).exists() or (out / "summary.md").exists()):
    raise FileExistsError(f"--out {out} holds files that are not an earlier demo's; the demo replaces stage1/ and "
                          "stage2/ there, so give it a new or empty folder")
  return out


def run_story(config: StoryConfig, print_fn: Callable[[str], None] = print) -> dict[str, Any]:
  """Runs the whole demo (module docstring) into ``config.out_dir``; returns the summary dict."""
  from vqloco.commands import stick_rollout  # noqa: PLC0415
  from vqloco.motion import builtin  # noqa: PLC0415

  start = time.perf_counter()
  out = check_demo_folder(config.out_dir)
  out.mkdir(parents=True, exist_ok=True)
  (out / DEMO_MARKER).touch()
  for name in ("stage1", "stage2"):  # a fresh story: runs from an earlier demo are replaced
    if (out / name).exists():
      import shutil  # noqa: PLC0415

      shutil.rmtree(out / name)

  def say(text: str) -> None:
    print_fn(f"[{(time.perf_counter() - start) / 60:5.1f} min] {text}")

  lib = builtin.builtin_library()
  say(f"built-in library: {lib.num_clips} clips, {float(lib.duration.sum()) / 60:.1f} min of motion")
  stage1 = _stage1(config, out, say)
  video = _video(config, out, say)
  stage2 = _stage2(config, out, say)
  stick = stick_rollout.run_stick(out / "stage2", config.stick_path, out / "stick", seed=config.seed)
  say(f"stick '{config.stick_path}': mean speed error {_number(stick['mean_speed_error'])} m/s, "
      f"mean height error {_number(stick['mean_height_error'])} m, {stick_rollout.fall_text(stick['fell_at_s'])}")
  shipped = _shipped(config, out, say)
  files = sorted(str(p.relative_to(out)) for p in out.rglob("*")
                 if p.is_file() and p.suffix in (".png", ".mp4", ".gif", ".json", ".csv"))
  summary = {"minutes": config.minutes, "walltime_s": time.perf_counter() - start, "stage1": stage1,
             "stage2": stage2, "stick": stick, "stick_path": config.stick_path, "video": video,
             "shipped": shipped, "files": files}
  fileio.write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")
  fileio.write_text_atomic(out / "summary.md", _markdown(summary))
  say(f"done: {out.resolve()} (summary.md, summary.json, {len(files)} files)")
  return summary
