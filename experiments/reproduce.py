"""Runs every paper study and writes ``OUT/report.md``: the figures and a table that compares each result
with the paper's claim, decided by the numeric rules below (``holds`` / ``does not hold`` /
``not enough budget``).

    python experiments/reproduce.py --budget small --out out/

Studies go to ``OUT/<study>/``; training runs to ``OUT/runs`` and are shared between studies (the main
run, all built-in clips with PS + ET and Δq̇, serves all of them; the sim-to-sim study exports the
action-space study's two policies and runs them in native MuJoCo). A rule first checks that the policy learned
enough for the comparison to mean anything (its *precondition*); if not, the verdict is
``not enough budget`` whatever the comparison says.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

if __package__ in (None, ""):
  sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from experiments import action_space, common, joint_curves, jump_ablation, per_gait_curves  # noqa: E402
from experiments import sim2sim_action_space  # noqa: E402

HOLDS, FAILS, NO_BUDGET = "holds", "does not hold", "not enough budget"
MIN_LEARNED_RETURN = 0.5  # Fig. 3: some gait must reach this normalized return
MIN_CURVE_POINTS = 3
MIN_ALIVE_FRACTION = 0.9  # Fig. 4: trials alive through the walk window
MAX_APEX_ERROR_M = 0.05  # Fig. 6: "consistent peak height"
HF_MARGIN = 1.2  # Fig. 7: Δq's knee >5 Hz power at least this many times Δq̇'s
MIN_SUCCESS = 0.6  # Fig. 8: the better action space succeeds at least this often
SIMILAR_SUCCESS, SIMILAR_RMSE = 0.2, 0.25  # Fig. 8: |Δ success| and relative |Δ RMSE|

STUDIES: dict[str, Callable[[Sequence[str]], dict]] = {
    "per_gait_curves": per_gait_curves.main, "joint_curves": joint_curves.main,
    "jump_ablation": jump_ablation.main, "action_space": action_space.main,
    "sim2sim_action_space": sim2sim_action_space.main,
}


def _finite(*values: Any) -> bool:
  return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def verdict(claim: str, figure: str, rule: str, measured: str, enough: bool, holds: bool) -> dict[str, str]:
  """One row of the claim table."""
  return {"figure": figure, "claim": claim, "rule": rule, "measured": measured,
          "verdict": NO_BUDGET if not enough else HOLDS if holds else FAILS}


def judge_per_gait(results: Mapping[str, Any]) -> dict[str, str]:
  """Fig. 3: stand and walk learn faster than run and jump (higher mean return over the curve), and the
  final jump return is below stand's and walk's. Precondition: >= 3 points and a final return >= 0.5."""
  mean, final = results.get("mean", {}), results.get("final", {})
  need = ("stand", "walk", "run", "jump")
  enough = (results.get("points", 0) >= MIN_CURVE_POINTS and all(_finite(final.get(g)) for g in need)
            and max(final.values(), default=0.0) >= MIN_LEARNED_RETURN)
  holds = enough and (min(mean["stand"], mean["walk"]) > max(mean["run"], mean["jump"])
                      and final["jump"] < min(final["stand"], final["walk"]))
  shown = ", ".join(f"{g} {mean[g]:.2f}/{final[g]:.2f}" for g in need if _finite(mean.get(g), final.get(g)))
  return verdict("stand and walk learn faster than run and jump; jump ends lowest", "Fig. 3",
                 f"min mean(stand, walk) > max mean(run, jump) and final jump < final stand, walk; needs "
                 f">= {MIN_CURVE_POINTS} points and a final return >= {MIN_LEARNED_RETURN}",
                 f"mean/final return: {shown or 'n/a'} ({results.get('points', 0)} points)", enough, holds)


def judge_joint_curves(results: Mapping[str, Any]) -> dict[str, str]:
  """Fig. 4: tracking is accurate at low speed and worse as speed rises: FL RMSE walk < run and walk <
  jump. Precondition: >= 90 % of the trials alive through the walk window, all three RMSEs finite."""
  clips = results.get("clips", {})
  rmse = {g: clips.get(g, {}).get("fl_joint_rmse_rad", float("nan")) for g in ("walk", "run", "jump")}
  alive = clips.get("walk", {}).get("alive_fraction", 0.0)
  enough = _finite(*rmse.values()) and alive >= MIN_ALIVE_FRACTION
  holds = enough and rmse["walk"] < rmse["run"] and rmse["walk"] < rmse["jump"]
  shown = ", ".join(f"{g} {v:.3f}" for g, v in rmse.items() if _finite(v))
  return verdict("joint tracking degrades as speed rises (walk best)", "Fig. 4",
                 f"FL RMSE walk < run and walk < jump; needs walk trials alive >= {MIN_ALIVE_FRACTION:.0%}",
                 f"FL RMSE (rad): {shown or 'n/a'}; walk alive {alive:.0%}", enough, holds)


def judge_jump(results: Mapping[str, Any]) -> dict[str, str]:
  """Fig. 6: PS + ET reaches the reference apexes: its mean |apex error| is below PS-only's and ET-only's
  and <= 5 cm. Precondition: every variant reached every apex (else the errors are not comparable)."""
  variants = results.get("variants", {})
  errors = {k: v.get("mean_abs_apex_error_m", float("nan")) for k, v in variants.items()}
  enough = (set(errors) == {"PS+ET", "PS only", "ET only"} and _finite(*errors.values()) and all(
      v.get("apexes_reached") == v.get("apexes") and v.get("apexes", 0) > 0 for v in variants.values()))
  holds = enough and errors["PS+ET"] < min(errors["PS only"], errors["ET only"]) and (
      errors["PS+ET"] <= MAX_APEX_ERROR_M)
  shown = ", ".join(f"{k} {v:.3f}" for k, v in errors.items() if _finite(v))
  reached = ", ".join(f"{k} {v.get('apexes_reached', 0)}/{v.get('apexes', 0)}" for k, v in variants.items())
  return verdict("PS + ET gives consistent jump apex heights", "Fig. 6",
                 f"mean |apex error| PS+ET < PS only, ET only and <= {MAX_APEX_ERROR_M} m; needs every "
                 "apex reached by every variant", f"|apex error| (m): {shown or 'n/a'}; reached {reached}",
                 enough, holds)


def judge_oscillation(results: Mapping[str, Any]) -> dict[str, str]:
  """Fig. 7: Δq oscillates the knee in turns: its >5 Hz knee power >= 1.2 x Δq̇'s. Precondition: both
  lived through at least one turn window."""
  spaces = results.get("action_spaces", {})
  dq, dv = spaces.get("delta_q", {}), spaces.get("delta_qdot", {})
  hf_q, hf_v = dq.get("knee_hf_power_sim", float("nan")), dv.get("knee_hf_power_sim", float("nan"))
  lived = dq.get("turn_windows_counted", 0) > 0 and dv.get("turn_windows_counted", 0) > 0
  enough = _finite(hf_q, hf_v) and lived
  holds = enough and hf_q >= HF_MARGIN * hf_v
  shown = f"Δq {hf_q:.2e}, Δq̇ {hf_v:.2e}" if _finite(hf_q, hf_v) else "n/a"
  return verdict("Δq shows knee oscillation during turns, Δq̇ is smoother", "Fig. 7",
                 f"knee power > 5 Hz in turns: Δq >= {HF_MARGIN} x Δq̇; needs a lived-through turn "
                 "for both",
                 f"knee HF power (rad²): {shown}", enough, holds)


def judge_sim_success(results: Mapping[str, Any]) -> dict[str, str]:
  """Fig. 8 (simulation): both action spaces perform similarly: |Δ success| <= 0.2 and relative |Δ RMSE|
  <= 25 %. Precondition: the episodes covered the whole clip and the better success rate >= 0.6."""
  spaces = results.get("action_spaces", {})
  dq, dv = spaces.get("delta_q", {}), spaces.get("delta_qdot", {})
  s_q, s_v = dq.get("success_rate", float("nan")), dv.get("success_rate", float("nan"))
  r_q, r_v = dq.get("joint_rmse_rad", float("nan")), dv.get("joint_rmse_rad", float("nan"))
  whole = results.get("recorded_s", 0.0) >= results.get("clip_duration_s", math.inf) - 0.05
  enough = _finite(s_q, s_v, r_q, r_v) and max(s_q, s_v) >= MIN_SUCCESS and whole
  holds = enough and abs(s_q - s_v) <= SIMILAR_SUCCESS and abs(r_q - r_v) <= SIMILAR_RMSE * max(r_q, r_v)
  shown = f"success Δq {s_q:.2f}, Δq̇ {s_v:.2f}; RMSE Δq {r_q:.3f}, Δq̇ {r_v:.3f} rad" if _finite(
      s_q, s_v, r_q, r_v) else "n/a"
  return verdict("in simulation Δq and Δq̇ track the sprint similarly", "Fig. 8 (sim)",
                 f"|Δ success| <= {SIMILAR_SUCCESS} and |Δ RMSE| <= {SIMILAR_RMSE:.0%}; needs a success "
                 f"rate >= {MIN_SUCCESS} over the whole clip", shown, enough, holds)


def judge_sim2sim(results: Mapping[str, Any]) -> dict[str, str]:
  """Fig. 8 (sim-to-sim; the paper's real robot): in native MuJoCo with latency and noise Δq̇ is smoother and
  succeeds at least as often: Δq's knee >5 Hz power >= 1.2 x Δq̇'s and success Δq̇ >= Δq. Precondition: both
  lived through a turn window, the episodes covered the whole clip and the better success rate >= 0.6."""
  spaces = results.get("action_spaces", {})
  dq, dv = spaces.get("delta_q", {}).get("native", {}), spaces.get("delta_qdot", {}).get("native", {})
  hf_q, hf_v = dq.get("knee_hf_power_sim", float("nan")), dv.get("knee_hf_power_sim", float("nan"))
  s_q, s_v = dq.get("success_rate", float("nan")), dv.get("success_rate", float("nan"))
  lived = dq.get("turn_windows_counted", 0) > 0 and dv.get("turn_windows_counted", 0) > 0
  whole = results.get("recorded_s", 0.0) >= results.get("clip_duration_s", math.inf) - 0.05
  enough = _finite(hf_q, hf_v, s_q, s_v) and lived and whole and max(s_q, s_v) >= MIN_SUCCESS
  holds = enough and hf_q >= HF_MARGIN * hf_v and s_v >= s_q
  shown = (f"native: knee HF Δq {hf_q:.2e}, Δq̇ {hf_v:.2e} rad²; success Δq {s_q:.2f}, Δq̇ {s_v:.2f}"
           if _finite(hf_q, hf_v, s_q, s_v) else "n/a")
  native = results.get("native", {})
  return verdict("on the robot Δq̇ tracks the sprint smoothly, Δq oscillates", "Fig. 8 (sim-to-sim)",
                 f"native MuJoCo, {native.get('latency_s', 0) * 1000:.0f} ms latency, noise "
                 f"{native.get('obs_noise', 0):g}: knee power > 5 Hz Δq >= {HF_MARGIN} x Δq̇ and success Δq̇ >= Δq; "
                 f"needs a lived-through turn for both and a success rate >= {MIN_SUCCESS} over the whole clip",
                 shown, enough, holds)


def claim_table(results: Mapping[str, Mapping[str, Any]]) -> list[dict[str, str]]:
  """The claim rows for the studies' results (``{study: results.json}``); missing studies are skipped."""
  judges = [("per_gait_curves", judge_per_gait), ("joint_curves", judge_joint_curves),
            ("jump_ablation", judge_jump), ("action_space", judge_oscillation),
            ("action_space", judge_sim_success), ("sim2sim_action_space", judge_sim2sim)]
  return [judge(results[study]) for study, judge in judges if study in results]


def render_report(
    results: Mapping[str, Mapping[str, Any]], rows: Sequence[Mapping[str, str]], budget: str
) -> str:
  """``report.md``: the claim table, then every study's figures (paths relative to OUT)."""
  lines = [f"# vqloco paper-study report (budget: {budget})", "",
           "Verdicts come from the numeric rules in experiments/reproduce.py.", "",
           "| figure | paper claim | rule | measured | verdict |", "| --- | --- | --- | --- | --- |"]
  lines += [f"| {r['figure']} | {r['claim']} | {r['rule']} | {r['measured']} | **{r['verdict']}** |"
            for r in rows]
  for study, result in results.items():
    lines += ["", f"## {study}", ""]
    lines += [f"![{study}]({study}/{name})" for name in result.get("figures", [])]
  return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
  """Runs the studies and writes ``OUT/report.md`` and ``OUT/claims.json``; returns ``{"claims", ...}``."""
  parser = common.make_parser(__doc__.splitlines()[0])
  parser.add_argument("--only", nargs="*", choices=sorted(STUDIES), help="run only these studies")
  parser.add_argument("--jump-clip-source", default="auto", choices=("auto", "builtin", "max"),
                      help="jump_ablation's --clip-source (builtin shares the main run as PS+ET)")
  args = parser.parse_args(argv)
  out, root = common.output_dir(args), common.runs_dir(args)
  results = {}
  for study, run in STUDIES.items():
    if args.only and study not in args.only:
      continue
    argv_study = ["--budget", args.budget, "--out", str(out / study), "--runs", str(root)]
    if study == "jump_ablation":
      argv_study += ["--clip-source", args.jump_clip_source]
    results[study] = run(argv_study)
  rows = claim_table(results)
  (out / "report.md").write_text(render_report(results, rows, args.budget))
  common.write_json(out / "claims.json", {"budget": args.budget, "claims": rows})
  return {"claims": rows, "results": results}


if __name__ == "__main__":
  main()
