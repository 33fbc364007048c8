"""Demos of the stage-1 tracker: recording (CLI), the file round trip, and clear errors for bad files."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.training import gait_helpers as helpers
from vqloco import cli
from vqloco.motion.clip import GAITS
from vqloco.training import demo_pairs as demos


@pytest.fixture(scope="module")
def demo_file():
  return helpers.demos_file()


def _arrays(path):
  with np.load(path) as data:
    return {k: data[k] for k in data.files}


def test_recorded_demos_round_trip(demo_file):
  loaded = demos.load_demos(demo_file, proprio_size=126, action_size=12)
  n = len(loaded)
  dt = 1.0 / 30.0
  # 2 clips x at most 1 s of control steps, fallen steps dropped
  assert 0 < n <= 2 * round(helpers.DEMO_SECONDS / dt)
  assert loaded.proprio.shape == (n, 126) and loaded.action.shape == (n, 12)
  assert loaded.clip_names == ("stand", "walk_straight") and loaded.gait_names == GAITS
  assert set(np.unique(loaded.clip_id)) <= {0, 1} and np.all(loaded.gait < len(GAITS))
  assert sum(loaded.steps_per_gait().values()) == n
  assert loaded.meta["seconds_per_clip"] == helpers.DEMO_SECONDS and loaded.meta["randomization"] is False
  assert loaded.meta["stage1_step"] == 2
  # The stand clip's first sᵖ: three identical proprio states of the reference (history at reset).
  first = loaded.proprio[np.nonzero(loaded.clip_id == 0)[0][0]]
  np.testing.assert_array_equal(first[:30], first[30:60])
  np.testing.assert_array_equal(first[90:], 0.0)  # no previous actions yet


def test_record_demos_cli_is_deterministic(demo_file, tmp_path, capsys):
  out = tmp_path / "again.npz"
  argv = ["record-demos", str(helpers.stage1_run()), "--out", str(out), "--seconds-per-clip",
          str(helpers.DEMO_SECONDS)]
  assert cli.main(argv) == 0
  assert "pairs" in capsys.readouterr().out
  a, b = _arrays(demo_file), _arrays(out)
  for key in ("proprio", "action", "gait", "clip_id"):
    np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_bad_demo_files_raise_clear_errors(demo_file, tmp_path):
  with pytest.raises(FileNotFoundError, match="demos file not found"):
    demos.load_demos(tmp_path / "missing.npz")
  junk = tmp_path / "junk.npz"
  junk.write_text("not a zip")
  with pytest.raises(ValueError, match="not a readable .npz"):
    demos.load_demos(junk)
  good = _arrays(demo_file)

  def write(name, **changes):
    path = tmp_path / f"{name}.npz"
    arrays = {**good, **changes}
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path

  with pytest.raises(ValueError, match=r"missing array\(s\) \['action'\]"):
    demos.load_demos(write("no_action", action=None))
  with pytest.raises(ValueError, match="'action' must be"):
    demos.load_demos(write("short", action=good["action"][:-1]))
  with pytest.raises(ValueError, match="'gait' labels"):
    demos.load_demos(write("labels", gait=np.full_like(good["gait"], 7)))
  with pytest.raises(ValueError, match="non-finite"):
    demos.load_demos(write("nan", proprio=np.full_like(good["proprio"], np.nan)))
  with pytest.raises(ValueError, match="'proprio' has 126 columns, the networks expect 120"):
    demos.load_demos(demo_file, proprio_size=120)
  with pytest.raises(ValueError, match="'meta' is not JSON"):
    demos.load_demos(write("meta", meta=np.asarray("{")))
  assert json.loads(str(good["meta"]))["control_dt"] == pytest.approx(1 / 30)


def test_gait_balanced_demo_sampling_draws_every_gait_equally():
  import jax
  import jax.numpy as jnp

  from vqloco.training import gait_ppo

  gait = np.array([0] * 90 + [2] * 9 + [4] * 1)  # stand-dominated, like a weak tracker's demos
  assert gait_ppo.demo_sampling_cdf(gait, balance_gaits=False) is None
  cdf = gait_ppo.demo_sampling_cdf(gait, balance_gaits=True)
  np.testing.assert_allclose(cdf[[89, 98, 99]], [1 / 3, 2 / 3, 1.0], atol=1e-6)
  pairs = gait_ppo.DemoPairs(jnp.zeros((100, 3)), jnp.zeros((100, 2)), jnp.asarray(cdf))
  index = np.asarray(gait_ppo.sample_demo_indices(pairs, jax.random.PRNGKey(0), (30000,)))
  assert index.min() >= 0 and index.max() <= 99
  share = np.bincount(gait[index], minlength=5)[[0, 2, 4]] / index.size
  np.testing.assert_allclose(share, [1 / 3] * 3, atol=0.015)
  uniform = np.asarray(gait_ppo.sample_demo_indices(pairs._replace(cdf=None), jax.random.PRNGKey(0), (30000,)))
  assert abs(np.mean(gait[uniform] == 0) - 0.9) < 0.015


def test_kickstart_draws_can_balance_the_commanded_heights():
  import jax
  import jax.numpy as jnp

  from vqloco.training import gait, gait_config, gait_ppo

  n = 200
  height = np.array([0.3] * 180 + [0.5] * 18 + [0.1] * 2, np.float32)  # few sit commands, as recorded
  gait_label = np.zeros(n, np.int32)
  context = np.zeros((n, 6), np.float32)
  context[:, 5] = height
  code = np.round(height * 10).astype(np.int32)  # 3 / 5 / 1: the code tells the draw's class
  loaded = demos.Demos(proprio=np.zeros((n, 126), np.float32), action=np.zeros((n, 12), np.float32),
                       gait=gait_label, clip_id=np.zeros(n, np.int32), clip_names=("x",), gait_names=GAITS, meta={},
                       code=code, context=context)
  kick = gait_config.GaitTrainConfig().with_overrides(["ppo.teacher_coef=1", "amp.balance_gaits=true"])
  assert gait.make_demo_pairs(loaded, kick, Path("d.npz"), num_codes=8).code_cdf is None
  balanced = jax.device_put(gait.make_demo_pairs(loaded, kick.with_overrides(["kickstart_balance_targets=true"]),
                                                 Path("d.npz"), num_codes=8))

  def draw(pairs):
    batch = jax.vmap(lambda _: gait_ppo.kickstart_minibatches(pairs, jax.random.PRNGKey(0), (4, 7500), 1.0),
                     axis_name=gait_ppo.AXIS)(jnp.zeros(1))
    return np.bincount(np.asarray(batch.code).reshape(-1), minlength=8)[[1, 3, 5]] / 30000

  np.testing.assert_allclose(draw(balanced), [1 / 3] * 3, atol=0.015)  # sit, walk, jump
  np.testing.assert_allclose(draw(balanced._replace(code_cdf=None)), [0.01, 0.9, 0.09], atol=0.01)
  rare = kick.with_overrides(['kickstart_heights=["sit", "jump"]'])  # walking left to PPO
  np.testing.assert_allclose(draw(jax.device_put(gait.make_demo_pairs(loaded, rare, Path("d.npz"), num_codes=8))),
                             [0.1, 0.0, 0.9], atol=0.01)  # as recorded among the sit and jump pairs
  rare_balanced = rare.with_overrides(["kickstart_balance_targets=true"])
  np.testing.assert_allclose(
      draw(jax.device_put(gait.make_demo_pairs(loaded, rare_balanced, Path("d.npz"), num_codes=8))),
      [0.5, 0.0, 0.5], atol=0.015)
  with pytest.raises(ValueError, match="kickstart_heights"):
    gait_config.GaitTrainConfig().with_overrides(['kickstart_heights=["sit", "trot"]'])
  with pytest.raises(ValueError, match="no pair commanding"):
    only_walk = dataclasses.replace(loaded, context=np.where(np.arange(6) == 5, 0.3, context).astype(np.float32))
    gait.make_demo_pairs(only_walk, rare, Path("d.npz"), num_codes=8)


def test_recorded_demos_carry_stage1_codes_and_commands(demo_file):
  loaded = demos.load_demos(demo_file)
  n = len(loaded)
  assert loaded.code.shape == (n,) and loaded.code.min() >= 0 and loaded.code.max() < 8  # the tiny codebook
  assert loaded.context.shape == (n, 6)
  stand, walk = loaded.clip_id == 0, loaded.clip_id == 1
  target_speed = np.linalg.norm(loaded.context[:, 3:5], axis=-1)
  assert np.all(target_speed[stand] < 0.05), target_speed[stand].max()  # the stand clip asks for 0 m/s
  # the walk's target speed is the reference root's mean horizontal speed over the next 0.5 s (steps 1/30 s)
  from vqloco.training import imitation

  clip = imitation.read_run_clips(helpers.stage1_run())[1]
  frame_t = np.arange(clip.root_pos.shape[0]) / clip.fps
  t = np.arange(int(walk.sum())) / 30.0
  at = lambda u: np.stack([np.interp(u, frame_t, clip.root_pos[:, i]) for i in range(2)], -1)  # noqa: E731
  expected = np.linalg.norm(at(t + demos.TARGET_WINDOW_S) - at(t), axis=-1) / demos.TARGET_WINDOW_S
  np.testing.assert_allclose(target_speed[walk], expected, atol=2e-3)
  np.testing.assert_allclose(loaded.context[:, 5], 0.3)  # stand and walk: the walk/run height class
  assert np.all((loaded.context[:, 2] > 0.05) & (loaded.context[:, 2] < 0.5))  # the robot's own root height (it sinks)


def test_demo_context_by_hand():
  import jax.numpy as jnp

  from vqloco.motion.clip import GAITS

  qpos = jnp.zeros(19).at[:3].set(jnp.array([5.0, 1.0, 0.22])).at[3:7].set(jnp.array([1.0, 0, 0, 0]))
  qvel = jnp.zeros(18).at[:3].set(jnp.array([0.7, -0.1, 0.3]))
  # the reference moves 0.5 m along +y in TARGET_WINDOW_S = 0.5 s: 1 m/s to the robot's left; it sits
  context = demos.demo_context(qpos, qvel, 0, 0, jnp.array([5.0, 1.0, 0.3]), jnp.array([5.0, 1.5, 0.3]),
                               jnp.asarray(0.1))
  np.testing.assert_allclose(np.asarray(context), [0.7, -0.1, 0.22, 0.0, 1.0, 0.1], atol=1e-6)
  assert demos.GAIT_TARGET_HEIGHT["jump"] == 0.5 and set(demos.GAIT_TARGET_HEIGHT) == set(GAITS)


def test_lookahead_target_height_asks_for_the_coming_sit_or_jump():
  # windows every 0.25 s from now to SIT_LOOKAHEAD_S = 1.5 s ahead; SIT_RELEASE_S = 0.25 s is index 1 and the
  # jump window (JUMP_LOOKAHEAD_S = 0.75 s) indices 0-3
  assert (demos.SIT_LOOKAHEAD_S, demos.SIT_RELEASE_S, demos.JUMP_LOOKAHEAD_S) == (1.5, 0.25, 0.75)
  windows = [[0.32, 0.32, 0.31, 0.29, 0.26, 0.22, 0.19],  # at rest, down 1.5 s from now -> sit
             [0.17, 0.17, 0.17, 0.17, 0.17, 0.17, 0.17],  # staying down -> sit
             [0.17, 0.18, 0.22, 0.30, 0.32, 0.32, 0.32],  # still down in 0.25 s -> sit
             [0.18, 0.21, 0.26, 0.30, 0.32, 0.32, 0.32],  # getting up -> walk
             [0.32, 0.23, 0.55, 0.40, 0.32, 0.32, 0.32],  # the take-off crouch with the apex in view -> jump
             [0.32, 0.32, 0.32, 0.32, 0.32, 0.55, 0.32],  # a jump beyond the jump window -> walk
             [0.32, 0.33, 0.31, 0.32, 0.33, 0.32, 0.31],  # standing, walking, running -> walk
             [0.45, 0.32, 0.25, 0.22, 0.20, 0.19, 0.18]]  # a landing, then down: the sit wins
  heights = demos.lookahead_target_height(np.array(windows), 0.25)
  np.testing.assert_allclose(np.asarray(heights), [0.1, 0.1, 0.1, 0.3, 0.5, 0.3, 0.3, 0.1])


def test_sit_and_jump_targets_lead_the_builtin_references(robot):
  """The sit command starts before the reference moves down (the robot still at rest) and gives way to walk
  before it is up; the jump command covers each take-off crouch and flight."""
  import jax.numpy as jnp

  from vqloco.motion import builtin
  from vqloco.motion.clip import MotionLibrary

  clips = {c.name: c for c in builtin.builtin_clips()}
  lib = MotionLibrary.from_clips([clips["sit"], clips["jump_standing"]], robot)
  for clip_id, name in enumerate(("sit", "jump_standing")):
    clip = clips[name]
    t = np.arange(0.0, clip.root_pos.shape[0] / clip.fps, 1 / 30)
    z = np.interp(t, np.arange(clip.root_pos.shape[0]) / clip.fps, clip.root_pos[:, 2])
    target = np.asarray(demos.target_height_ahead(lib, jnp.full(t.shape, clip_id), jnp.asarray(t), 1 / 30))
    if name == "sit":
      lead, release = demos.SIT_LOOKAHEAD_S, demos.SIT_RELEASE_S
      down = z < demos.SIT_BELOW_M
      starts, ends = t[1:][down[1:] & ~down[:-1]], t[:-1][down[:-1] & ~down[1:]]
      assert len(starts) == len(ends) == 2  # the clip sits twice
      for a, b in zip(starts, ends):
        np.testing.assert_allclose(target[(t > a - lead + 0.05) & (t < b - release - 0.05)], 0.1)  # down, staying
        np.testing.assert_allclose(target[(t > b - release + 0.05) & (t < b + 0.5)], 0.3)  # getting up: walk
      assert np.all(target[t < starts[0] - lead - 0.05] == np.float32(0.3))  # standing before it
      first = np.argmax(target == np.float32(0.1))
      assert z[first] > z[0] - 0.003  # the first sit command comes while the reference still stands
    else:
      lead = demos.JUMP_LOOKAHEAD_S
      apexes = t[1:-1][(z[1:-1] > z[:-2]) & (z[1:-1] >= z[2:]) & (z[1:-1] > 0.5)]
      assert len(apexes) == 6
      for apex in apexes:
        np.testing.assert_allclose(target[(t > apex - lead + 0.1) & (t <= apex)], 0.5)  # crouch, take-off, flight
      assert set(np.unique(target)) == {np.float32(0.3), np.float32(0.5)}


def test_demo_codes_are_optional_but_complete_and_required_for_kickstarting(demo_file, tmp_path):
  from vqloco.training import gait, gait_config

  good = _arrays(demo_file)
  legacy = tmp_path / "legacy.npz"
  np.savez(legacy, **{k: v for k, v in good.items() if k not in ("code", "context")})
  old = demos.load_demos(legacy)
  assert old.code is None and old.context is None
  half = tmp_path / "half.npz"
  np.savez(half, **{k: v for k, v in good.items() if k != "context"})
  with pytest.raises(ValueError, match="only one of 'code' / 'context'"):
    demos.load_demos(half)
  bad = tmp_path / "bad_context.npz"
  np.savez(bad, **{**good, "context": good["context"][:, :5]})
  with pytest.raises(ValueError, match=r"'context' must be finite \[N=\d+, 6\]"):
    demos.load_demos(bad)
  kick = gait_config.GaitTrainConfig().with_overrides(["ppo.teacher_coef=1"])
  with pytest.raises(ValueError, match="has no 'code' / 'context' arrays; re-record"):
    gait.make_demo_pairs(old, kick, legacy, num_codes=8)
  with pytest.raises(ValueError, match="the stage-1 codebook has 4 codes"):
    gait.make_demo_pairs(demos.load_demos(demo_file), kick, demo_file, num_codes=min(4, int(good["code"].max())))
  pairs = gait.make_demo_pairs(demos.load_demos(demo_file), kick, demo_file, num_codes=8)
  assert pairs.code.shape == pairs.proprio.shape[:1] and pairs.context.shape[1] == 6
  assert gait.make_demo_pairs(old, gait_config.GaitTrainConfig(), legacy, num_codes=8).code is None


def test_demos_from_several_start_times_reach_the_middle_of_a_clip(tmp_path):
  path = tmp_path / "starts.npz"
  info = demos.record_demos(helpers.stage1_run(), path, seconds_per_clip=0.2, starts_per_clip=2)
  loaded = demos.load_demos(path)
  assert loaded.meta["starts_per_clip"] == 2 and len(loaded) <= 2 * 2 * 6 and info["pairs"] == len(loaded)
  speed = np.linalg.norm(loaded.context[:, 3:5], axis=-1)
  walk = loaded.clip_id == 1
  # walk_straight: the reference stands for its first 1.1 s and walks at ~0.4 m/s mid-clip, which only the
  # second start (half the clip's duration) reaches within 0.2 s
  assert speed[walk].min() < 0.05 and speed[walk].max() > 0.25, speed[walk]
  assert np.all(speed[~walk] < 0.05)
  with pytest.raises(ValueError, match="starts_per_clip >= 1"):
    demos.record_demos(helpers.stage1_run(), path, starts_per_clip=0)
