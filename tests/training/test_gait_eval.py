"""Stage-2 evaluation: the Fig. 9 grid layout, switch times by hand, evaluate_gait outputs, CLI smoke."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.training import gait_helpers as helpers
from vqloco import cli
from vqloco.training import gait_eval

DT = 1.0 / 30.0
TINY = gait_eval.GaitEvalConfig(speeds=(1.0, 2.5), directions_deg=(0.0, 90.0, 270.0), seconds=0.5, switch_s=0.2,
                                settle_s=0.1, episodes=2, stick_path="jump")


def test_default_grid_is_the_papers_and_one_batch():
  config = gait_eval.GaitEvalConfig()
  commands, headings, cols = gait_eval.build_commands(config, DT)
  assert len(config.speeds) * len(config.directions_deg) == 6 * 16 == 96
  assert commands.shape == (150, 96 + 12 + 4, 3)  # 5 s; grid + 3 heights x 4 directions + 4 switches
  grid = commands[0, cols["grid"]]
  np.testing.assert_allclose(grid[:16, 0], np.radians(np.arange(16) * 22.5), rtol=1e-6)
  np.testing.assert_allclose(grid[::16, 1], [0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
  np.testing.assert_array_equal(headings[cols["grid"]], grid[:, 0])  # start facing the target
  height = commands[0, cols["height"]]  # sits are tested standing still, the others at height_speed
  np.testing.assert_allclose(height[:, 2], np.repeat([0.1, 0.3, 0.5], 4))
  np.testing.assert_allclose(height[:, 1], [0.0] * 4 + [1.0] * 8)
  switch = commands[:, cols["switch"]]
  k = int(round(config.switch_s / DT))
  np.testing.assert_allclose(switch[k - 1, 0, 1:], [1.0, 0.3])  # walk_to_run before ...
  np.testing.assert_allclose(switch[k, 0, 1:], [2.5, 0.3])  # ... and after the change


def test_evaluation_scores_the_papers_context_reward_whatever_the_run_trained_with():
  from vqloco.envs import gait_activation as gait_env
  from vqloco.rewards import context as context_reward

  trained = dataclasses.replace(gait_env.default_gait_config(), reward=context_reward.ContextRewardConfig(
      coef_direction=3.0, coef_speed=2.0, velocity_error="vector"))
  assert gait_eval.PROTOCOL_REWARD == context_reward.ContextRewardConfig()  # coefficients 1, the speed error
  for randomization in (True, False):
    config = gait_eval.eval_env_config(trained, num_steps=10_000, randomization=randomization)
    assert config.reward == gait_eval.PROTOCOL_REWARD
    assert config.max_episode_steps == 10_001
    assert config.randomization == (trained.randomization if randomization
                                    else gait_env.eval_gait_config(trained).randomization)
    assert config.targets == trained.targets and config.termination == trained.termination
  assert gait_env.eval_gait_config(trained).randomization != trained.randomization  # the two settings differ


def test_randomized_evaluation_draws_the_papers_randomization_whatever_the_run_trained_with():
  from vqloco.envs import gait_activation as gait_env
  from vqloco.envs import randomize
  from vqloco.training import evaluate

  paper = gait_env.default_gait_config()
  skewed = dataclasses.replace(paper, randomization=dataclasses.replace(
      paper.randomization, friction_power=2.0, torque_limit_range=(17.0, 18.0), push_force_range=(0.0, 30.0)))
  protocol = evaluate.protocol_randomization(paper.robot)
  assert protocol == randomize.RandomizationConfig(torque_limit_range=(16.0, 20.0))  # the paper's Sec. II-D
  for trained in (paper, skewed):
    on = gait_eval.eval_env_config(trained, num_steps=10, randomization=True)
    assert on.randomization == protocol
    assert gait_eval.eval_env_config(trained, num_steps=10, randomization=False).randomization.enabled is False
  assert skewed.randomization != protocol  # so the skewed run is evaluated on other draws than it trained on
  assert evaluate.trained_under_protocol(paper.randomization, paper.robot)  # meta.trained_randomization_is_protocol
  assert evaluate.trained_under_protocol(gait_env.eval_gait_config(paper).randomization, paper.robot)  # enabled aside
  assert not evaluate.trained_under_protocol(skewed.randomization, paper.robot)


def test_switch_time_by_hand():
  # held 1.0 before step 10; target 2.5: nearer the new target once |v - 2.5| < |v - 1.0|, i.e. v > 1.75.
  values = np.concatenate([np.full(10, 1.0), [1.2, 1.5, 1.8, 2.4, 2.5]])
  assert gait_eval.switch_time(values, 1.0, 2.5, 10, DT) == pytest.approx(3 * DT)  # third step after
  assert gait_eval.switch_time(np.full(20, 1.0), 1.0, 2.5, 10, DT) is None


def test_evaluate_gait_writes_json_csv_and_polar_png(tmp_path):
  a = helpers.gait_runs()[0]
  result = gait_eval.evaluate_gait(a, json_path=tmp_path / "e.json", out_dir=tmp_path / "fig", config=TINY)
  assert len(result["grid"]) == 6 and set(result["grid"][0]) == {"speed", "direction_deg", "reward"}
  rewards = np.array([r["reward"] for r in result["grid"]])
  assert np.all((rewards >= 0) & (rewards <= 1))
  assert 0.0 <= result["mean_context_reward"] <= 1.0
  assert set(result["height"]) == {"0.1", "0.3", "0.5"} == set(result["height_apex"])
  for key, mean in result["height"].items():
    assert mean is None or result["height_apex"][key] >= mean - 1e-6
  assert result["height_separated"] in (True, False, None)
  assert set(result["switch_times"]) == set(gait_eval.SWITCHES)
  assert result["meta"]["num_envs"] == (6 + 12 + 4) * 2 and result["meta"]["step"] == 4
  assert result["meta"]["randomization"] == "protocol" and result["meta"]["settings"] == ["protocol", "off"]
  assert result["meta"]["trained_randomization_is_protocol"] is True
  assert result["meta"]["protocol_reward"]["coef_direction"] == 1.0 and result["meta"]["trained_reward_is_protocol"]
  slow = [r["reward"] for r in result["grid"] if r["speed"] <= 1.5]
  assert result["mean_velocity_tracking_reward_le_1_5"] == pytest.approx(np.mean(slow))
  for block in (result, result["nominal"]):  # the headline (the protocol's randomization) and the nominal block
    stick = block["stick"]["jump"]
    assert set(stick) == {"speed_error_m_s", "heading_error_deg", "stalled_s", "fell", "episodes"}
    assert 0.0 <= stick["stalled_s"] <= 7.0 and isinstance(stick["fell"], bool)
    assert stick["speed_error_m_s"] is None or 0.0 <= stick["speed_error_m_s"] < 5.0
  assert result["stick"]["jump"]["episodes"] == 2 and result["nominal"]["stick"]["jump"]["episodes"] == 1
  assert "nominal" not in result["nominal"] and set(result["nominal"]["height"]) == {"0.1", "0.3", "0.5"}
  assert json.loads((tmp_path / "e.json").read_text())["grid"] == result["grid"]
  with open(tmp_path / "fig" / "grid.csv") as f:
    rows = list(csv.DictReader(f))
  assert len(rows) == 6 and float(rows[0]["speed"]) == 1.0
  png = tmp_path / "fig" / "fig9_velocity_tracking.png"
  assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_evaluate_gait_cli_uses_the_full_grid(tmp_path, capsys):
  a = helpers.gait_runs()[0]
  out = tmp_path / "cli.json"
  assert cli.main(["evaluate-gait", str(a), "--json", str(out), "--seconds", "0.2", "--randomization", "off",
                   "--stick-path", "none"]) == 0
  result = json.loads(out.read_text())
  assert len(result["grid"]) == 96 and {"grid", "mean_context_reward", "height", "switch_times",
                                         "mean_velocity_tracking_reward_le_1_5"} <= set(result)
  assert result["meta"]["randomization"] is False and "nominal" not in result and "stick" not in result
  printed = capsys.readouterr().out
  assert "nominal: velocity tracking reward" in printed and "root height per target: 0.1 m -> " in printed
  assert "at <= 1.5 m/s" in printed and "gait switches: walk_to_run" in printed
  assert cli._format_heights({"0.1": 0.25, "0.5": None}) == "0.1 m -> 0.250 m, 0.5 m -> fell"
  assert cli.main(["evaluate-gait", str(tmp_path / "nope"), "--json", str(out)]) == 2


def test_compare_gait_plots_grids_side_by_side_with_per_speed_means(tmp_path, capsys):
  def grid(scale):  # reward falls with speed, scaled per policy
    return [{"speed": s, "direction_deg": d, "reward": scale * (1.0 - s / 4)} for s in (0.5, 1.0, 1.5, 2.0)
            for d in (0.0, 90.0, 180.0, 270.0)]

  files = []
  for name, scale in (("dqdot", 1.0), ("dq", 0.5)):
    path = tmp_path / name / "eval.json"
    path.parent.mkdir()
    path.write_text(json.dumps({"grid": grid(scale), "mean_context_reward": 0.1}))
    files.append(str(path))
  out = tmp_path / "side.png"
  assert cli.main(["compare-gait", *files, "--labels", "Δq̇", "Δq", "--out", str(out)]) == 0
  printed = capsys.readouterr().out
  # Δq̇: speeds 0.5..1.5 -> 0.875, 0.75, 0.625, mean 0.75; Δq half of it
  assert "Δq̇: mean 0.688, at <= 1.5 m/s 0.750; per speed 0.5 / 1 / 1.5 / 2 m/s: 0.875 / 0.750 / 0.625 / 0.500" in printed
  assert "Δq: mean 0.344, at <= 1.5 m/s 0.375" in printed
  assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
  wide = gait_eval.plot_polar_grids({"a": grid(1.0)}, tmp_path / "one.png")
  assert out.stat().st_size > wide.stat().st_size  # two panels
  (tmp_path / "bad.json").write_text(json.dumps({"grid": [{"speed": 1.0}]}))
  with pytest.raises(ValueError, match=r"bad.json: field 'grid' must be"):
    gait_eval.read_eval_grid(tmp_path / "bad.json")
  assert cli.main(["compare-gait", files[0], "--labels", "a", "b", "--out", str(out)]) == 2
  assert cli.main(["compare-gait", *files, "--out", str(out)]) == 0  # labels default to the folders
  assert "dqdot: mean 0.688" in capsys.readouterr().out


def test_height_separation_by_hand():
  mean = {"0.1": 0.20, "0.3": 0.31, "0.5": 0.30}  # a jump's mean can sit below walking (crouch, landing)
  assert gait_eval.height_separation(mean, {"0.1": 0.25, "0.3": 0.33, "0.5": 0.45}) is True
  assert gait_eval.height_separation(mean, {"0.1": 0.25, "0.3": 0.33, "0.5": 0.33}) is False  # no higher apex
  assert gait_eval.height_separation({**mean, "0.1": 0.31}, {"0.1": 0.3, "0.3": 0.33, "0.5": 0.45}) is False
  assert gait_eval.height_separation({**mean, "0.5": None}, {"0.1": 0.3, "0.3": 0.33, "0.5": None}) is None


def test_stick_tracking_metrics_by_hand():
  dt = 0.1
  cmd_dir = np.zeros(10)
  cmd_speed = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.1, 0.1])  # asked to move on steps 2-7
  # achieved: stalled (0.1 < 0.25 m/s) on steps 2-4, then 1 m/s at 90 deg off on 5-7
  velocity = np.zeros((10, 2))
  velocity[2:5] = [0.1, 0.0]
  velocity[5:8] = [0.0, 1.0]
  alive = np.ones(10, bool)
  m = gait_eval.stick_tracking_metrics(cmd_dir, cmd_speed, velocity, alive, dt)
  assert m["speed_error_m_s"] == pytest.approx((3 * 0.9 + 2 * 0.1) / 10)
  assert m["heading_error_deg"] == pytest.approx((3 * 0.0 + 3 * 90.0) / 6)
  assert m["stalled_s"] == pytest.approx(0.3) and m["fell"] is False
  alive[6:] = False  # a fall at step 6: later steps do not count
  m = gait_eval.stick_tracking_metrics(cmd_dir, cmd_speed, velocity, alive, dt)
  assert m["fell"] is True and m["speed_error_m_s"] == pytest.approx((3 * 0.9 + 0.0) / 6)
  assert m["heading_error_deg"] == pytest.approx(90.0 / 4)
  # wrap-around: commanded 350 deg, achieved 10 deg is 20 deg off, not 340
  m = gait_eval.stick_tracking_metrics(np.full(1, np.radians(350)), np.ones(1),
                                       np.array([[np.cos(np.radians(10)), np.sin(np.radians(10))]]), np.ones(1, bool), dt)
  assert m["heading_error_deg"] == pytest.approx(20.0)


def test_average_episodes_means_and_unmeasured_values():
  def result(reward, sit, switch):
    return {"grid": [{"speed": 1.0, "direction_deg": 0.0, "reward": reward}],
            "mean_velocity_tracking_reward": reward, "mean_velocity_tracking_reward_le_1_5": reward,
            "mean_context_reward": reward / 2, "fall_fraction": 0.0 if sit else 1.0,
            "height": {"0.1": sit, "0.3": 0.31, "0.5": 0.30}, "height_apex": {"0.1": sit, "0.3": 0.33, "0.5": 0.45},
            "height_separated": None, "switch": {"walk_to_run": {"seconds": switch, "measured": "speed",
                                                                 "fell": switch is None}},
            "switch_times": {"walk_to_run": switch}}

  avg = gait_eval.average_episodes([result(0.2, 0.2, 0.5), result(0.6, None, None), result(0.4, 0.24, 1.0)])
  assert avg["grid"][0]["reward"] == pytest.approx(0.4) and avg["mean_context_reward"] == pytest.approx(0.2)
  assert avg["height"]["0.1"] == pytest.approx(0.22) and avg["fall_fraction"] == pytest.approx(1 / 3)
  assert avg["switch"]["walk_to_run"] == {"seconds": pytest.approx(0.75), "measured": "speed",
                                          "fell": pytest.approx(1 / 3), "measured_episodes": 2}
  assert avg["switch_times"] == {"walk_to_run": pytest.approx(0.75)} and avg["height_separated"] is True
  assert gait_eval.average_episodes([result(0.3, None, None)])["switch_times"]["walk_to_run"] is None


def test_gait_eval_config_checks_episodes_and_stick_path():
  with pytest.raises(ValueError, match="episodes"):
    gait_eval.GaitEvalConfig(episodes=0)
  with pytest.raises(ValueError, match="stick_path"):
    gait_eval.GaitEvalConfig(stick_path="zigzag")
  assert gait_eval.GaitEvalConfig(stick_path=None).stick_path is None


def test_periodic_evaluation_and_warm_start_of_a_stage2_run(tmp_path):
  """train-gait --init-from --eval-every: the new run continues the source's iteration count from its
  learner and discriminator, and logs the periodic evaluation's eval/* metrics; the evaluator's compiled
  rollouts give what a fresh evaluate_setting gives."""
  import dataclasses  # noqa: PLC0415

  import jax  # noqa: PLC0415

  from vqloco.training import checkpoint, gait, metrics_log  # noqa: PLC0415

  a = helpers.gait_runs()[0]
  evaluator = gait_eval.PeriodicEvaluator(config=TINY)
  run = tmp_path / "branch"
  summary = gait.train_gait_activation(helpers.gait_config_tiny(), helpers.stage1_run(), demos=helpers.demos_file(),
                                       run_dir=run, iterations=helpers.GAIT_ITERATIONS + 2, progress=False,
                                       eval_every=2, evaluate=evaluator, init_from=a)
  assert (summary["start_iteration"], summary["iterations"]) == (helpers.GAIT_ITERATIONS, helpers.GAIT_ITERATIONS + 2)
  metrics = metrics_log.read_metrics(run)
  np.testing.assert_array_equal(metrics["step"], [5, 6])
  tracking = metrics["eval/velocity_tracking"]
  assert np.isnan(tracking[0]) and 0.0 <= tracking[1] <= 1.0
  for key in ("eval/velocity_tracking_le_1_5", "eval/height_walk", "eval/apex_jump", "eval/fall_fraction",
              "eval/jump_speed_error_m_s", "eval/switch_walk_to_run_s"):
    assert key in metrics, key
  assert 0.1 < metrics["eval/height_walk"][1] < 0.6
  records = metrics_log.read_eval_records(run)  # the evaluation's record, at its iteration
  assert [r["step"] for r in records] == [6] and isinstance(records[0]["record"], dict) and records[0]["record"]
  # The warm start took the source's optimizers: their step counts went on from the source's.
  source, _ = checkpoint.load_checkpoint(a)
  branch, _ = checkpoint.load_checkpoint(run)
  earlier, _ = checkpoint.load_checkpoint(a, step=2)

  def counts(state):
    return [int(np.asarray(x)) for p, x in jax.tree_util.tree_leaves_with_path(state)
            if "opt_state" in jax.tree_util.keystr(p) and "count" in jax.tree_util.keystr(p)]

  per_two = [s - e for s, e in zip(counts(source), counts(earlier))]
  assert counts(source) and all(d > 0 for d in per_two)
  assert counts(branch) == [s + d for s, d in zip(counts(source), per_two)]
  policy = gait.load_gait_policy(a)
  again = evaluator(policy).metrics
  fresh = gait_eval.periodic_metrics(gait_eval.evaluate_setting(policy, TINY, randomization=True))
  assert again.keys() == fresh.keys()
  for key in fresh:
    np.testing.assert_allclose(again[key], fresh[key], err_msg=key)
  assert int(np.asarray(source["iteration"])) == helpers.GAIT_ITERATIONS
  # Another stage-1 checkpoint under the same networks is refused by name.
  other = gait.load_gait_run_config(a)
  other = dataclasses.replace(other, stage1={**other.stage1, "step": 999})
  with pytest.raises(ValueError, match="step 999.*same decoder"):
    gait.warm_start(None, a, other)


def test_train_gait_rejects_bad_eval_options(tmp_path, capsys):
  argv = ["train-gait", "--stage1", str(helpers.stage1_run()), "--demos", str(helpers.demos_file()), "--out",
          str(tmp_path / "r"), "--iterations", "1", "--eval-every", "2", "--eval-episodes", "0"]
  assert cli.main(argv) == 2
  assert "--eval-episodes" in capsys.readouterr().err
  assert not (tmp_path / "r").exists()
