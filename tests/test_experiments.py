"""The paper-study scripts (experiments/): every study end to end on the hidden ``tiny`` budget (one shared
set of runs; marked slow, ``pytest -m slow tests/test_experiments.py``), the analysis helpers on hand-made
signals, and reproduce.py's claim rules on hand-made numbers."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments import common, reproduce, rollout
from vqloco.motion import labels as labels_lib
from vqloco.motion.clip import GAITS, MotionClip
from vqloco.motion.kinematics import np_quat_from_yaw


# ----------------------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def report(tmp_path_factory):
  """reproduce.py on the tiny budget (2 iterations on 16 envs, 0.3 s episodes); the built-in jump clip
  so that PS+ET is the shared main run (4 training runs in all)."""
  out = tmp_path_factory.mktemp("reproduce")
  result = reproduce.main(["--budget", "tiny", "--out", str(out), "--jump-clip-source", "builtin"])
  return out, result


EXPECTED = {
    "per_gait_curves": ["per_gait_curves.png", "per_gait_curves.csv", "results.json"],
    "joint_curves": ["joint_curves.png", "joint_curves.csv", "joint_curves_metrics.csv", "results.json"],
    "jump_ablation": ["jump_ablation.png", "jump_ablation.csv", "jump_apex_errors.csv", "results.json"],
    "action_space": ["action_space_joints.png", "action_space_success.png", "action_space.csv",
                     "action_space_metrics.csv", "results.json"],
    "sim2sim_action_space": ["sim2sim_action_space.png", "sim2sim_knee.png", "sim2sim_action_space_metrics.csv",
                             "results.json"],
}


@pytest.mark.slow  # 4 tiny training runs: ~3 min warm, ~7.5 min cold on 2 cores
def test_every_study_writes_its_files(report):
  out, _ = report
  for study, names in EXPECTED.items():
    for name in names:
      path = out / study / name
      assert path.is_file() and path.stat().st_size > 0, path
    assert (out / study / names[0]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  runs = sorted(p.name for p in (out / "runs").iterdir())
  assert runs == ["action_delta_q_tiny", "jump_et_only_tiny", "jump_ps_only_tiny", "main_tiny"]


@pytest.mark.slow  # 4 tiny training runs: ~3 min warm, ~7.5 min cold on 2 cores
def test_report_has_the_claim_table_and_figures(report):
  out, result = report
  text = (out / "report.md").read_text()
  assert text.count("| Fig.") == 6
  for study, names in EXPECTED.items():
    assert f"]({study}/{names[0]})" in text
  claims = json.loads((out / "claims.json").read_text())["claims"]
  assert [c["verdict"] for c in claims] == [reproduce.NO_BUDGET] * 6  # 2 iterations learn nothing
  assert claims == result["claims"]


@pytest.mark.slow  # 4 tiny training runs: ~3 min warm, ~7.5 min cold on 2 cores
def test_study_numbers_are_in_range(report):
  out, result = report
  curve = result["results"]["per_gait_curves"]
  assert curve["points"] == 1 and curve["curve"][0]["iteration"] == 2
  for gait, value in curve["final"].items():
    assert gait in GAITS and 0.0 <= value <= 1.0
  joints = result["results"]["joint_curves"]
  assert set(joints["clips"]) == {"walk", "run", "jump"}
  assert all(c["trials"] == 2 and 0 <= c["alive_fraction"] <= 1 for c in joints["clips"].values())
  assert joints["recorded_s"] == pytest.approx(0.3, abs=0.04)
  jump = result["results"]["jump_ablation"]
  assert jump["clip"] == "jump_standing[0:481]" and jump["clip_duration_s"] == pytest.approx(8.0)
  assert set(jump["variants"]) == {"PS+ET", "PS only", "ET only"}
  assert jump["variants"]["PS+ET"]["apexes"] == 3
  spaces = result["results"]["action_space"]["action_spaces"]
  assert set(spaces) == {"delta_q", "delta_qdot"}
  for m in spaces.values():
    assert m["trials"] == 2 and 0 <= m["success_rate"] <= 1 and 0 < m["joint_rmse_rad"] < 3
  assert len(result["results"]["action_space"]["turn_windows_s"]) == 2  # sprint_turns: two sharp turns


@pytest.mark.slow  # 4 tiny training runs: ~3 min warm, ~7.5 min cold on 2 cores
def test_a_second_call_reuses_the_runs(report, capsys):
  out, _ = report
  before = common.done_iterations(out / "runs" / "main_tiny")
  run_dir = common.ensure_main_run(common.budget_of("tiny"), out / "runs")
  assert common.done_iterations(run_dir) == before == 2
  assert "[train]" not in capsys.readouterr().out


# ---------------------------------------------------------------------------------------- helpers


def test_segment_ends_and_budget_errors():
  small = common.budget_of("small")
  assert common.segment_ends(small) == [10, 20, 30]
  assert common.segment_ends(common.budget_of("tiny")) == [2]
  with pytest.raises(ValueError, match="--budget 'huge'"):
    common.budget_of("huge")
  spec = common.RunSpec("x", env={"action_space": "delta_q"}, seed=3)
  config = common.train_config(small, spec)
  got = (config.seed, common.env_config(spec).action_space.value, config.checkpoint_every, config.ppo.num_envs)
  assert got == (3, "delta_q", 10, 64)


def test_high_frequency_power_separates_a_fast_sine():
  dt = 1.0 / 30.0
  t = np.arange(90) * dt  # 3 s
  slow = 0.3 * np.sin(2 * np.pi * 2.0 * t)  # 2 Hz stride
  fast = slow + 0.05 * np.sin(2 * np.pi * 8.0 * t)  # + an 8 Hz wobble
  p_slow, p_fast = rollout.high_frequency_power(slow, dt), rollout.high_frequency_power(fast, dt)
  # a sine of amplitude a has mean power a²/2 per sample: 0.05² / 2 = 1.25e-3 above 5 Hz
  assert p_fast == pytest.approx(1.25e-3, rel=0.15)
  assert p_slow < 0.05 * p_fast
  assert rollout.high_frequency_power(np.zeros(3), dt) == 0.0


def _clip(yaw: np.ndarray, height: np.ndarray, fps: float = 60.0) -> MotionClip:
  n = len(yaw)
  pos = np.stack([np.zeros(n), np.zeros(n), height], axis=1)
  return MotionClip(name="c", source="test", fps=fps, root_pos=pos, root_quat=np_quat_from_yaw(yaw),
                    joint_pos=np.zeros((n, 12)), gait=np.ones(n, np.int8))


def test_turn_windows_and_apexes_on_a_hand_made_clip():
  fps, n = 60.0, 600  # 10 s
  t = np.arange(n) / fps
  yaw_rate = np.where((t >= 2.0) & (t < 3.0), 2.0, 0.0) + np.where((t >= 6.0) & (t < 6.2), 2.0, 0.0)
  yaw = np.cumsum(yaw_rate) / fps
  height = 0.3 + 0.3 * np.exp(-((t - 4.0) / 0.1) ** 2)  # one 0.6 m apex at 4 s
  clip = _clip(yaw, height, fps)
  windows = rollout.turn_windows(clip)
  assert len(windows) == 1  # the 0.2 s turn is shorter than 0.3 s
  assert windows[0][0] == pytest.approx(2.0, abs=0.05) and windows[0][1] == pytest.approx(3.0, abs=0.05)
  assert rollout.apex_steps(clip, 1.0 / 30.0) == [120]
  sliced = common.slice_clip(clip, 60, 181)
  assert sliced.name == "c[60:181]" and sliced.duration == pytest.approx(2.0)
  with pytest.raises(ValueError, match="slice"):
    common.slice_clip(clip, 10, 11)


def test_apex_errors_and_per_gait_return():
  ref = np.array([0.3, 0.5, 0.6, 0.5, 0.3, 0.3])
  sim = np.array([0.3, 0.4, 0.5, 0.55, 0.3, 0.3])
  alive = np.array([True, True, True, True, False, False])
  rows = labels_lib.apex_errors(ref, sim, alive, [2, 4], half_window=1)
  assert rows[0]["sim_peak_m"] == pytest.approx(0.55) and rows[0]["abs_error_m"] == pytest.approx(0.05)
  assert math.isnan(rows[1]["abs_error_m"])  # the episode was over by then
  # 2 steps x 2 envs: env 0 walks (rewards 1.0, 0.5), env 1 stands (0.8, then fallen -> 0)
  traj = rollout.Trajectory(
      time_s=np.array([[0.0, 0.0], [0.1, 0.1]]), joint_pos=None, ref_joint_pos=None, root_pos=None,
      ref_root_pos=None, reward=np.array([[1.0, 0.8], [0.5, 0.9]]), gait=np.array([[1, 0], [1, 0]]),
      alive=np.array([[True, True], [True, False]]), fell=None)
  in_clip = rollout.clip_steps(traj, [1.0, 1.0], 1.0 / 30.0)
  assert rollout.per_gait_return(traj, in_clip, GAITS) == pytest.approx({"stand": 0.4, "walk": 0.75})


# ------------------------------------------------------------------------------------- claim rules


def _curve(mean: dict, final: dict, points: int = 5) -> dict:
  return {"mean": mean, "final": final, "points": points}


def test_fig3_rule():
  good = _curve({"stand": 0.8, "walk": 0.7, "run": 0.5, "jump": 0.3},
                {"stand": 0.9, "walk": 0.85, "run": 0.7, "jump": 0.5})
  assert reproduce.judge_per_gait(good)["verdict"] == reproduce.HOLDS
  bad = _curve({"stand": 0.8, "walk": 0.4, "run": 0.5, "jump": 0.3}, good["final"])  # walk slower than run
  assert reproduce.judge_per_gait(bad)["verdict"] == reproduce.FAILS
  unlearned = _curve(good["mean"], {"stand": 0.3, "walk": 0.2, "run": 0.1, "jump": 0.0})
  assert reproduce.judge_per_gait(unlearned)["verdict"] == reproduce.NO_BUDGET
  one_point = _curve(good["mean"], good["final"], points=1)
  assert reproduce.judge_per_gait(one_point)["verdict"] == reproduce.NO_BUDGET


def test_fig4_rule():
  def res(walk, run, jump, alive=1.0):
    return {"clips": {"walk": {"fl_joint_rmse_rad": walk, "alive_fraction": alive},
                      "run": {"fl_joint_rmse_rad": run}, "jump": {"fl_joint_rmse_rad": jump}}}
  assert reproduce.judge_joint_curves(res(0.05, 0.1, 0.2))["verdict"] == reproduce.HOLDS
  assert reproduce.judge_joint_curves(res(0.15, 0.1, 0.2))["verdict"] == reproduce.FAILS
  assert reproduce.judge_joint_curves(res(0.05, 0.1, 0.2, alive=0.5))["verdict"] == reproduce.NO_BUDGET
  assert reproduce.judge_joint_curves(res(0.05, 0.1, float("nan")))["verdict"] == reproduce.NO_BUDGET


def test_fig6_rule():
  def res(ps_et, ps, et, reached=3):
    return {"variants": {k: {"mean_abs_apex_error_m": v, "apexes_reached": reached, "apexes": 3}
                         for k, v in (("PS+ET", ps_et), ("PS only", ps), ("ET only", et))}}
  assert reproduce.judge_jump(res(0.03, 0.08, 0.1))["verdict"] == reproduce.HOLDS
  assert reproduce.judge_jump(res(0.07, 0.08, 0.1))["verdict"] == reproduce.FAILS  # above 5 cm
  assert reproduce.judge_jump(res(0.03, 0.02, 0.1))["verdict"] == reproduce.FAILS
  assert reproduce.judge_jump(res(0.03, 0.08, 0.1, reached=2))["verdict"] == reproduce.NO_BUDGET


def _spaces(hf_q, hf_v, s_q=0.8, s_v=0.8, r_q=0.1, r_v=0.1, windows=2, recorded_s=19.6):
  return {"recorded_s": recorded_s, "clip_duration_s": 19.55, "action_spaces": {
      "delta_q": {"knee_hf_power_sim": hf_q, "turn_windows_counted": windows, "success_rate": s_q,
                  "joint_rmse_rad": r_q},
      "delta_qdot": {"knee_hf_power_sim": hf_v, "turn_windows_counted": windows, "success_rate": s_v,
                     "joint_rmse_rad": r_v}}}


def test_fig7_and_fig8_rules():
  assert reproduce.judge_oscillation(_spaces(3e-3, 1e-3))["verdict"] == reproduce.HOLDS
  assert reproduce.judge_oscillation(_spaces(1.1e-3, 1e-3))["verdict"] == reproduce.FAILS  # < 1.2 x
  assert reproduce.judge_oscillation(_spaces(3e-3, 1e-3, windows=0))["verdict"] == reproduce.NO_BUDGET
  assert reproduce.judge_sim_success(_spaces(0, 0, 0.8, 1.0, 0.10, 0.11))["verdict"] == reproduce.HOLDS
  assert reproduce.judge_sim_success(_spaces(0, 0, 0.4, 1.0))["verdict"] == reproduce.FAILS
  assert reproduce.judge_sim_success(_spaces(0, 0, 0.8, 0.8, 0.1, 0.2))["verdict"] == reproduce.FAILS
  assert reproduce.judge_sim_success(_spaces(0, 0, 0.2, 0.4))["verdict"] == reproduce.NO_BUDGET
  short = _spaces(0, 0, 0.8, 1.0, 0.10, 0.11, recorded_s=8.0)  # success over part of the clip only
  assert reproduce.judge_sim_success(short)["verdict"] == reproduce.NO_BUDGET


def test_fig8_sim2sim_rule():
  def res(hf_q, hf_v, s_q, s_v, windows=2, recorded_s=19.6):
    native = lambda hf, s: {"native": {"knee_hf_power_sim": hf, "success_rate": s,  # noqa: E731
                                       "turn_windows_counted": windows}}
    return {"recorded_s": recorded_s, "clip_duration_s": 19.55, "native": {"latency_s": 0.02, "obs_noise": 1.0},
            "action_spaces": {"delta_q": native(hf_q, s_q), "delta_qdot": native(hf_v, s_v)}}

  assert reproduce.judge_sim2sim(res(3e-3, 1e-3, 0.4, 0.8))["verdict"] == reproduce.HOLDS
  assert "20 ms latency" in reproduce.judge_sim2sim(res(3e-3, 1e-3, 0.4, 0.8))["rule"]
  assert reproduce.judge_sim2sim(res(3e-3, 1e-3, 0.8, 0.6))["verdict"] == reproduce.FAILS  # Δq succeeds more
  assert reproduce.judge_sim2sim(res(1e-3, 1e-3, 0.4, 0.8))["verdict"] == reproduce.FAILS  # no oscillation
  assert reproduce.judge_sim2sim(res(3e-3, 1e-3, 0.2, 0.4))["verdict"] == reproduce.NO_BUDGET
  assert reproduce.judge_sim2sim(res(3e-3, 1e-3, 0.4, 0.8, windows=0))["verdict"] == reproduce.NO_BUDGET
  assert reproduce.judge_sim2sim(res(3e-3, 1e-3, 0.4, 0.8, recorded_s=0.3))["verdict"] == reproduce.NO_BUDGET


def test_report_rendering():
  rows = reproduce.claim_table({"action_space": {**_spaces(3e-3, 1e-3), "figures": ["a.png"]}})
  assert [r["figure"] for r in rows] == ["Fig. 7", "Fig. 8 (sim)"]
  text = reproduce.render_report({"action_space": {"figures": ["a.png"]}}, rows, "small")
  assert "(budget: small)" in text and "![action_space](action_space/a.png)" in text
  assert "**holds**" in text
