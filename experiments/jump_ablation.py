"""Paper Fig. 6: root height over an ~8 s clip with three jumps: reference vs PS+ET, PS only and ET only
(PS: prioritized clip sampling, vqloco.envs.sampler; ET: early termination incl. the jump obstacles).

The three policies train on the same clips with the same budget; PS off is the ``uniform`` sampler, ET off
is ``termination.early_termination = false``. PS+ET is the main run (shared with the other studies) when
the test clip comes from the built-in library. Test clip (``--clip-source``): ``builtin`` cuts the first
8 s of the built-in ``jump_standing`` (three jumps); ``max`` is the real Max clip ``dog_jump_002_ret``
(9.4 s, three jumps; then the three runs train on the built-in clips plus it); ``auto`` picks ``max`` when
the shared data is there. Every policy plays the clip from its start with randomization off and without
early termination, so each curve covers the whole clip.

    python experiments/jump_ablation.py --budget small --out out/jump_ablation

Writes ``jump_ablation.png``, ``jump_ablation.csv`` (root heights), ``jump_apex_errors.csv`` and
``results.json`` (per variant: mean |apex error|, m, over the apexes the episode reached).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

if __package__ in (None, ""):
  sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments import common, rollout  # noqa: E402
from vqloco.motion import formats  # noqa: E402
from vqloco.motion import labels as labels_lib  # noqa: E402
from vqloco.training import policy_io  # noqa: E402

STUDY = "jump_ablation"
MAX_CLIP = "lifelike_max_motions/dog_jump_002_ret.txt"
BUILTIN_CLIP, BUILTIN_SECONDS = "jump_standing", 8.0
APEX_HALF_WINDOW_S = labels_lib.APEX_HALF_WINDOW_S
VARIANTS = {  # name: (env overrides, plot colour) -- the paper's colours
    "PS+ET": ({}, "tab:blue"),
    "PS only": ({"termination": {"early_termination": False}}, "tab:green"),
    "ET only": ({"sampler": {"mode": "uniform"}}, "black"),
}


def test_clip(source: str) -> tuple[Any, str | tuple[str, ...]]:
  """(test clip, training clips) for ``--clip-source``.

  Raises:
    FileNotFoundError: ``max`` without the shared data.
    ValueError: an unknown source.
  """
  if source not in ("auto", "builtin", "max"):
    raise ValueError(f"--clip-source {source!r}: expected auto, builtin or max")
  path = common.shared_clip_file(MAX_CLIP)
  if source == "max" and path is None:
    raise FileNotFoundError(f"--clip-source max: shared data file {MAX_CLIP} not found")
  if source == "max" or (source == "auto" and path is not None):
    return formats.load_clips([path])[0], (common.MAIN_CLIPS, str(path))
  from vqloco.motion import builtin  # noqa: PLC0415

  clip = common.clip_by_name(builtin.builtin_clips(), BUILTIN_CLIP)
  return common.slice_clip(clip, 0, int(round(BUILTIN_SECONDS * clip.fps)) + 1), common.MAIN_CLIPS


def variant_specs(train_clips: str | tuple[str, ...]) -> dict[str, common.RunSpec]:
  """The run of every variant (PS+ET on the built-in clips is the main run)."""
  suffix = "" if train_clips == common.MAIN_CLIPS else "_max"
  specs = {}
  for name, (env, _) in VARIANTS.items():
    stem = "main" if not env and not suffix else "jump_" + name.lower().replace("+", "_").replace(" ", "_")
    specs[name] = common.RunSpec(f"{stem}{suffix}", clips=train_clips, env=env)
  return specs


def train_variants(budget: common.Budget, root: Path, specs: dict[str, common.RunSpec]) -> dict[str, Path]:
  """Run directory of every variant (trained if needed)."""
  return {name: (common.ensure_main_run(budget, root) if spec == common.main_run_spec()
                 else common.ensure_run(spec, budget, root)) for name, spec in specs.items()}


def apex_table(clip: Any, trajs: dict[str, rollout.Trajectory], dt: float) -> list[dict[str, Any]]:
  """Per variant and reference apex: reference apex, simulated peak within ±0.3 s, |error|, m."""
  apexes = rollout.apex_steps(clip, dt)
  half = int(round(APEX_HALF_WINDOW_S / dt))
  rows = []
  for name, traj in trajs.items():
    errors = labels_lib.apex_errors(traj.ref_root_pos[:, 0, 2], traj.root_pos[:, 0, 2], traj.alive[:, 0],
                                 apexes, half)
    rows += [{"variant": name, "apex": i, "time_s": e["step"] * dt, **e} for i, e in enumerate(errors)]
  return rows


def summarize_apexes(rows: Sequence[dict[str, Any]], num_apexes: int) -> dict[str, dict[str, float]]:
  """Per variant: mean |apex error| over the reached apexes (NaN when none), and how many were reached."""
  out = {}
  for name in VARIANTS:
    errors = [r["abs_error_m"] for r in rows if r["variant"] == name and np.isfinite(r["abs_error_m"])]
    out[name] = {"mean_abs_apex_error_m": float(np.mean(errors)) if errors else float("nan"),
                 "apexes_reached": len(errors), "apexes": num_apexes}
  return out


def plot_heights(trajs: dict[str, rollout.Trajectory], path: Path) -> tuple[Path, list[dict[str, Any]]]:
  """Root height against time: the reference in red, one curve per variant."""
  fig, ax = common.figure_axes(size=(7.0, 3.5))
  first = next(iter(trajs.values()))
  t = first.time_s[:, 0]
  ax.plot(t, first.ref_root_pos[:, 0, 2], "-", color="tab:red", label="reference")
  rows = [{"time_s": float(x), "reference_m": float(h)} for x, h in zip(t, first.ref_root_pos[:, 0, 2])]
  for name, traj in trajs.items():
    height = rollout.mask_dead(traj.root_pos[:, 0, 2], traj.alive[:, 0])
    ax.plot(t, height, "-", color=VARIANTS[name][1], label=name)
    for row, h in zip(rows, height):
      row[name] = float(h)
  ax.set_xlabel("clip time (s)")
  ax.set_ylabel("root height (m)")
  ax.legend(loc="upper right")
  ax.set_title("Jumping: root height (cf. paper Fig. 6)")
  return common.save_figure(fig, path), rows


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the study (see module docstring); returns the results dict."""
  parser = common.make_parser(__doc__.splitlines()[0])
  parser.add_argument("--clip-source", default="auto", choices=("auto", "builtin", "max"))
  args = parser.parse_args(argv)
  budget, out, root = common.budget_of(args.budget), common.output_dir(args), common.runs_dir(args)
  clip, train_clips = test_clip(args.clip_source)
  runs = train_variants(budget, root, variant_specs(train_clips))
  policies = {name: policy_io.load_policy(run) for name, run in runs.items()}
  base = policies["PS+ET"].run.env  # one evaluation env for all: ET off so every curve spans the clip
  env = dataclasses.replace(base, termination=dataclasses.replace(base.termination, early_termination=False))
  recorder = rollout.make_recorder([clip], env, policies["PS+ET"].nets, randomization=False,
                                   max_seconds=budget.eval_seconds)
  trajs = {name: recorder.record(p, [0]) for name, p in policies.items()}
  figure, series = plot_heights(trajs, out / f"{STUDY}.png")
  rows = apex_table(clip, trajs, recorder.env.dt)
  common.write_csv(out / f"{STUDY}.csv", series)
  common.write_csv(out / "jump_apex_errors.csv", rows or [{"variant": "", "apex": ""}])
  payload = {"figures": [figure.name], "clip": clip.name, "clip_duration_s": clip.duration,
             "recorded_s": recorder.num_steps * recorder.env.dt,
             "variants": summarize_apexes(rows, len(rollout.apex_steps(clip, recorder.env.dt))),
             "runs": {k: str(v) for k, v in runs.items()}}
  return common.finish(out, STUDY, budget, payload)


if __name__ == "__main__":
  main()
