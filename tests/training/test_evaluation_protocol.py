"""The evaluation protocol's pieces: gait classes of clips, the jump apex error and the per-class blocks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vqloco import robot as robot_lib
from vqloco.motion import builtin
from vqloco.motion.clip import GAITS, MotionLibrary
from vqloco.training import evaluate, imitation

DT = 1.0 / 30.0


@pytest.fixture(scope="module")
def library():
  return MotionLibrary.from_clips(builtin.builtin_clips(), robot_lib.make_robot())


def test_gait_classes_of_the_builtin_clips(library):
  """Jump clips are jump although most of their frames walk or stand; the sprint is run; sit is sit."""
  classes = {name: evaluate.clip_gait_class(library, c, DT) for c, name in enumerate(library.names)}
  expected = {"stand": "stand", "walk_straight": "walk", "walk_square": "walk", "trot_circle": "run",
              "sprint_turns": "run", "jump_running": "jump", "jump_standing": "jump", "jump_long": "jump",
              "jump_circle": "jump", "sit": "sit", "sit_mirror": "sit", "jump_running_mirror": "jump"}
  assert {k: classes[k] for k in expected} == expected
  assert evaluate.clip_gait(library, library.names.index("jump_running")) == "walk"  # the dominant label
  # the apex steps are the reference's root-height peaks above 0.5 m, at the control rate
  c = library.names.index("jump_standing")
  steps = evaluate.clip_jump_apex_steps(library, c, DT)
  start = int(library.start_idx[c])
  fps = float(library.fps[c])
  heights = np.asarray(library.root_pos[start : start + int(library.num_frames[c]), 2])
  assert len(steps) == 6
  for s in steps:
    assert heights[int(round(s * DT * fps))] > 0.5


def _result(root_height, ref_height, alive, normalized_return, success):
  b, t = np.shape(root_height)
  zeros = np.zeros(b)
  return evaluate.EpisodeResult(
      normalized_return=np.asarray(normalized_return, np.float32), success=np.asarray(success),
      length=np.asarray(alive, np.float32).sum(axis=1), joint_sq_error=zeros, root_pos_error=zeros,
      stance_slip=zeros, reasons=np.zeros((b, len(evaluate.REASONS)), bool),
      code_counts=np.zeros((b, len(GAITS), 4), np.int32), root_height=np.asarray(root_height),
      ref_root_height=np.asarray(ref_height), alive=np.asarray(alive))


def test_summarize_reports_the_apex_error_of_the_windows_lived_through():
  """Two episodes of one clip with apexes at steps 10 and 30: episode 0 peaks 0.05 m low at both, episode 1
  peaks 0.1 m high at the first and falls before the second (left out of the mean, counted as not reached)."""
  t = 40
  ref = np.full(t, 0.3)
  ref[10], ref[30] = 0.6, 0.55
  sim0 = np.full(t, 0.3)
  sim0[12], sim0[28] = 0.55, 0.50  # within ±0.3 s = 9 steps of the apexes
  sim1 = np.full(t, 0.3)
  sim1[9] = 0.7
  alive = np.ones((2, t), bool)
  alive[1, 20:] = False
  res = _result([sim0, sim1], [ref, ref], alive, [0.5, 0.2], [True, False])
  row = evaluate.summarize(res, np.array([0, 0]), 1, DT, apex_steps=[[10, 30]])[0]
  assert row["jump_apexes"] == 2 and row["jump_apexes_reached"] == 0.75
  np.testing.assert_allclose(row["jump_apex_error_m"], np.mean([0.05, 0.05, 0.1]), atol=1e-6)
  assert "jump_apexes" not in evaluate.summarize(res, np.array([0, 0]), 1, DT, apex_steps=[[]])[0]


def test_protocol_block_means_per_class_and_pooled_apex_error():
  rows = [{"normalized_return": 0.9, "success_rate": 1.0, "episodes": 4},
          {"normalized_return": 0.5, "success_rate": 0.5, "episodes": 4},
          {"normalized_return": 0.3, "success_rate": 0.0, "episodes": 4,
           "jump_apex_error_m": 0.1, "jump_apexes": 2, "jump_apexes_reached": 0.5},
          {"normalized_return": 0.7, "success_rate": 1.0, "episodes": 4,
           "jump_apex_error_m": 0.04, "jump_apexes": 3, "jump_apexes_reached": 1.0}]
  block = evaluate.protocol_block(rows, ["walk", "walk", "jump", "jump"])
  assert block["by_gait"] == {"walk": {"normalized_return": pytest.approx(0.7), "success_rate": 0.75, "clips": 2},
                              "jump": {"normalized_return": pytest.approx(0.5), "success_rate": 0.5, "clips": 2}}
  assert block["mean_normalized_return"] == pytest.approx(0.6)
  # 4 of the 8 apex windows of clip 2 and all 12 of clip 3 were reached: weights 4 and 12
  assert block["jump_apex_error_m"] == pytest.approx((0.1 * 4 + 0.04 * 12) / 16)
  assert block["jump_apexes_reached"] == pytest.approx(16 / 20)
  none = evaluate.protocol_block([dict(rows[2], jump_apexes_reached=0.0, jump_apex_error_m=math.nan)], ["jump"])
  assert math.isnan(none["jump_apex_error_m"]) and none["jump_apexes_reached"] == 0.0
  assert evaluate.json_safe({"a": [math.nan, 1.0], "b": math.inf}) == {"a": [None, 1.0], "b": None}


def lifted_start(clip, frames: int = 12, lift: float = 0.2):
  """``clip`` with its root raised by lift · (1 − k / frames)² over its first ``frames`` frames (a start in
  the air that comes down smoothly), renamed ``<name>_lifted``."""
  k = np.arange(clip.root_pos.shape[0])
  root = np.array(clip.root_pos, np.float64)
  root[:, 2] += lift * np.clip(1.0 - k / frames, 0.0, None) ** 2
  return dataclasses.replace(clip, name=clip.name + "_lifted", root_pos=root)


def test_protocol_episodes_start_at_the_first_grounded_frame(library):
  """Every built-in clip starts grounded (t = 0); a clip that starts in the air starts at the first frame whose
  lowest foot centre is within GROUNDED_FOOT_HEIGHT_M of the floor, and its apexes count from there."""
  np.testing.assert_array_equal(evaluate.clip_start_times(library), np.zeros(library.num_clips))
  stand = next(c for c in builtin.builtin_clips() if c.name == "stand")
  lifted = MotionLibrary.from_clips([stand, lifted_start(stand)], robot_lib.make_robot())
  s = int(lifted.start_idx[1])
  lowest = np.asarray(lifted.foot_pos[s : s + 20, :, 2]).min(axis=-1)
  first = int(np.argmax(lowest <= evaluate.GROUNDED_FOOT_HEIGHT_M))
  assert 5 <= first <= 11 and lowest[first - 1] > evaluate.GROUNDED_FOOT_HEIGHT_M
  np.testing.assert_allclose(evaluate.clip_start_times(lifted), [0.0, first / float(lifted.fps[1])], atol=1e-6)
  c = library.names.index("jump_standing")
  steps = evaluate.clip_jump_apex_steps(library, c, DT)
  later = evaluate.clip_jump_apex_steps(library, c, DT, start_s=steps[1] * DT - 0.05)
  assert len(later) == len(steps) - 1  # the first apex lies before the start: left out
  np.testing.assert_allclose(later, np.asarray(steps[1:]) - steps[1] + 0.05 / DT, atol=1.0)  # from the start


def test_sit_depth_is_the_robot_height_over_the_reference_s_held_sit():
  """The reference sits at 0.16 m over steps 4-7 (within the 3 cm band of its lowest); the robot holds 0.24 m
  there, except in episode 1, which falls at step 6: the mean is over the 4 + 2 steps lived through."""
  ref = np.array([0.32, 0.30, 0.25, 0.20, 0.16, 0.17, 0.16, 0.18, 0.25, 0.32])
  sim = np.array([0.32, 0.31, 0.28, 0.26, 0.24, 0.24, 0.24, 0.24, 0.28, 0.32])
  alive = np.ones((2, 10), bool)
  alive[1, 6:] = False
  out = evaluate.sit_depth(np.stack([sim, sim]), np.stack([ref, ref]), alive)
  assert out["sit_steps"] == 6
  np.testing.assert_allclose(out["sit_ref_root_height_m"], (0.16 + 0.17 + 0.16 + 0.18 + 0.16 + 0.17) / 6)
  np.testing.assert_allclose(out["sit_root_height_m"], 0.24)
  np.testing.assert_allclose(out["sit_height_error_m"], 0.24 - out["sit_ref_root_height_m"])
  none = evaluate.sit_depth(np.stack([sim]), np.stack([ref]), np.zeros((1, 10), bool))
  assert none["sit_steps"] == 0 and math.isnan(none["sit_root_height_m"])
  res = _result([sim, sim], [ref, ref], alive, [0.5, 0.2], [True, False])
  rows = evaluate.summarize(res, np.array([0, 0]), 1, DT, sit_clips=[True])
  assert rows[0]["sit_steps"] == 6
  assert "sit_steps" not in evaluate.summarize(res, np.array([0, 0]), 1, DT, sit_clips=[False])[0]
  block = evaluate.protocol_block(rows + [{**rows[0], "sit_steps": 2, "sit_root_height_m": 0.16,
                                           "sit_height_error_m": 0.0}], ["sit", "sit"])
  np.testing.assert_allclose(block["sit_root_height_m"], (6 * 0.24 + 2 * 0.16) / 8)
  logged = imitation._eval_metrics(rows, ["sit"], "eval_randomized")
  np.testing.assert_allclose(logged["eval_randomized/sit_root_height_m"], 0.24)
  assert "eval/sit_root_height_m" not in imitation._eval_metrics(
      evaluate.summarize(res, np.array([0, 0]), 1, DT), ["walk"], "eval")
