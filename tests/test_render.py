"""Offscreen rendering: frames, the reference ghost, obstacles, mp4/gif files, stage-1 videos and errors.

Frames are tiny (64 x 48) and few, so software GL keeps these tests fast. Every test that draws skips with
the reason when no OpenGL backend works on this machine (vqloco.render.check_rendering).
"""

from __future__ import annotations

import dataclasses
import os
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import vqloco  # noqa: F401  (MUJOCO_GL default before mujoco is imported)
from vqloco import cli, render, training
from vqloco import robot as robot_lib
from vqloco.envs.obstacles import Obstacles
from vqloco.training import imitation

W, H = 64, 48
STEPS = 6  # control steps of every stage-1 video here: one rollout length, so one compiled program
CLIPS = "builtin:walk_straight,trot_straight"
TINY = ["num_envs=2", "unroll_length=4", "num_minibatches=1", "update_epochs=1", "checkpoint_every=1",
        "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"]


@pytest.fixture(scope="module")
def gl():
  reason = render.check_rendering()
  if reason is not None:
    pytest.skip(reason)


@pytest.fixture(scope="module")
def poses(robot):
  """[4, nq] the home pose walking 0.1 m/frame along +x, and a reference with the front thighs raised."""
  qpos = np.tile(robot.home_qpos, (4, 1))
  qpos[:, robot.root_qpos_adr] = 0.1 * np.arange(4)
  ghost = qpos.copy()
  ghost[:, robot.joint_qpos_adr[[1, 4]]] -= 0.8
  ghost[:, robot.root_qpos_adr + 2] += 0.08
  return qpos, ghost


@pytest.fixture(scope="module")
def frames(gl, poses):
  qpos, ghost = poses
  return {
      "plain": render.render_frames(qpos, None, width=W, height=H),
      "overlay": render.render_frames(qpos, ghost, width=W, height=H),
      "beside": render.render_frames(qpos, ghost, width=W, height=H,
                                     style=render.RenderStyle(ghost_layout="beside")),
  }


def test_frames_have_the_shape_dtype_and_are_not_blank(frames):
  for name, f in frames.items():
    assert f.shape == (4, H, W, 3) and f.dtype == np.uint8, name
    assert f.reshape(4, -1).std(axis=1).min() > 10.0, name  # floor, sky and robot, not one colour


def test_the_ghost_visibly_changes_the_image(frames):
  plain = frames["plain"].astype(np.int32)
  for layout in ("overlay", "beside"):
    diff = np.abs(frames[layout].astype(np.int32) - plain).max(axis=-1)  # [T, H, W]
    changed = (diff > 30).mean(axis=(1, 2))
    assert changed.min() > 0.01, (layout, changed)  # >1% of the pixels change by > 30/255 in every frame


def test_the_robot_is_darker_than_its_ghost(gl, robot):
  """The sim robot alone vs the ghost alone (robot moved out of view): the ghost is the light one."""
  home = robot.home_qpos[None]
  away = home.copy()
  away[0, robot.root_qpos_adr : robot.root_qpos_adr + 3] = (0.0, 0.0, -5.0)  # the sim robot under the floor
  floor = render.render_frames(away, None, width=W, height=H, camera=render.CameraConfig(track=False))
  sim = render.render_frames(home, None, width=W, height=H)[0].astype(np.float64)
  ghost = render.render_frames(away, home, width=W, height=H, camera=render.CameraConfig(track=False))
  base = floor[0].astype(np.float64)
  sim_mask = np.abs(sim - base).max(-1) > 30
  ghost_mask = np.abs(ghost[0] - base).max(-1) > 30
  assert sim_mask.mean() > 0.02 and ghost_mask.mean() > 0.02
  assert sim[sim_mask].mean() < base[sim_mask].mean() - 40  # dark robot on the light floor
  assert ghost[0][ghost_mask].mean() > sim[sim_mask].mean() + 60


def test_obstacles_are_drawn_and_invalid_slots_are_not(gl, robot):
  qpos = robot.home_qpos[None]
  box = Obstacles(center=jnp.array([[0.3, 0.0, 0.1], [0.0, 0.0, 0.1]]), yaw=jnp.zeros(2),
                  valid=jnp.array([True, False]), half_size=jnp.array([0.01, 0.25, 0.1]))
  none = dataclasses.replace(box, valid=jnp.zeros(2, bool))
  plain = render.render_frames(qpos, width=W, height=H)
  drawn = render.render_frames(qpos, obstacles=box, width=W, height=H)
  hidden = render.render_frames(qpos, obstacles=none, width=W, height=H)
  np.testing.assert_array_equal(hidden, plain)
  per_frame = dataclasses.replace(box, center=box.center[None], yaw=box.yaw[None], valid=box.valid[None])
  np.testing.assert_array_equal(render.render_frames(qpos, obstacles=per_frame, width=W, height=H), drawn)
  red = (drawn[0, ..., 0].astype(int) - drawn[0, ..., 2]) > 60  # the obstacle colour (0.85, 0.35, 0.2)
  assert red.mean() > 0.005 and not ((plain[0, ..., 0].astype(int) - plain[0, ..., 2]) > 60).any()


def test_camera_track_is_an_exponential_smoother():
  # s = 0.5: p0 = 0, p1 = 0 + 0.5 (2 - 0) = 1, p2 = 1 + 0.5 (2 - 1) = 1.5; y stays 3.
  xy = np.array([[0.0, 3.0], [2.0, 3.0], [2.0, 3.0]])
  np.testing.assert_allclose(render.compute_camera_track(xy, 0.5), [[0, 3], [1, 3], [1.5, 3]])
  np.testing.assert_allclose(render.compute_camera_track(xy, 1.0), xy)


def test_mp4_and_gif_are_written_and_read_back(frames, tmp_path):
  f = frames["overlay"]
  mp4 = render.write_video(f, tmp_path / "v.mp4", fps=30)
  gif = render.write_video(f, tmp_path / "v.gif", fps=30)
  back_mp4, back_gif = render.read_video(mp4), render.read_video(gif)
  assert back_mp4.shape == back_gif.shape == (4, H, W, 3)
  assert np.abs(back_mp4.astype(int) - f).mean() < 12  # lossy H.264 but the same picture
  assert np.abs(back_gif.astype(int) - f).mean() < 12  # 256-colour palette
  assert sorted(p.name for p in tmp_path.iterdir()) == ["v.gif", "v.mp4"]  # no temporary files left
  odd = render.write_video(f[:, :47, :63], tmp_path / "odd.mp4", fps=30)  # H.264: padded to even
  assert render.read_video(odd).shape == (4, 48, 64, 3)


def test_bad_inputs_raise_clear_errors(gl, tmp_path, robot):
  f = np.zeros((2, 8, 8, 3), np.uint8)
  with pytest.raises(ValueError, match=r"\.mp4"):
    render.write_video(f, tmp_path / "v.avi")
  with pytest.raises(ValueError, match="uint8"):
    render.write_video(f.astype(np.float32), tmp_path / "v.mp4")
  with pytest.raises(ValueError, match=r"qpos: expected qpos of shape \[T >= 1, 19\]"):
    render.render_frames(np.zeros((2, 12)), width=W, height=H)
  with pytest.raises(ValueError, match="ghost_qpos: 1 frames, expected 2"):
    render.render_frames(np.tile(robot.home_qpos, (2, 1)), robot.home_qpos[None], width=W, height=H)
  with pytest.raises(ValueError, match="ghost_layout"):
    render.RenderStyle(ghost_layout="above")
  with pytest.raises(FileNotFoundError, match="video not found"):
    render.read_video(tmp_path / "missing.mp4")


# ------------------------------------------------------------------------------------- stage-1 videos


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
  """A tiny stage-1 run (1 iteration) on the built-in walk and trot."""
  out = tmp_path_factory.mktemp("render_run") / "run"
  config = training.TrainConfig().with_overrides(TINY)
  imitation.train_imitation(config, clips=CLIPS, run_dir=out, iterations=1, progress=False,
                           eval_every=0)
  return out


def test_render_imitation_writes_sim_vs_reference_videos(gl, run_dir, tmp_path):
  out = tmp_path / "trot.mp4"
  result = render.render_imitation(run_dir, "trot_straight", out, seconds=STEPS / 30, gif=True,
                                   width=W, height=H)
  assert result["paths"] == [str(out), str(out.with_suffix(".gif"))]
  assert result["frames"] == STEPS and result["ended"] == "seconds"  # falls do not end it
  assert result["seconds"] == pytest.approx(STEPS / 30) and result["checkpoint_step"] == 1
  for path in result["paths"]:
    video = render.read_video(path)
    assert video.shape == (STEPS, H, W, 3) and video.reshape(STEPS, -1).std(axis=1).min() > 10
  assert 0.0 <= result["joint_rmse_rad"] < 3.0 and np.isfinite(result["root_pos_error_m"])


def test_rollout_starts_at_the_reference_and_tracks_the_clip(gl, run_dir):
  policy = vqloco.load_policy(run_dir)
  env = render.make_render_env(policy, run_dir)
  roll = render.rollout_imitation(policy, env, env.library.clip_index("walk_straight"), STEPS)
  assert roll.qpos.shape == roll.ref_qpos.shape == (STEPS, env.physics.robot.model.nq)
  np.testing.assert_allclose(roll.qpos[0], roll.ref_qpos[0], atol=1e-5)  # reference-state init at t = 0
  r = env.physics.robot.root_qpos_adr
  assert roll.ref_qpos[-1, r] > roll.ref_qpos[0, r]  # the reference walks forward (+x)
  assert roll.codes.shape == (STEPS,) and roll.obstacles.center.shape[0] == STEPS


def test_render_errors_name_the_problem(gl, run_dir, tmp_path, capsys):
  with pytest.raises(ValueError, match="no clip 'gallop'.*trot_straight"):
    render.render_imitation(run_dir, "gallop", tmp_path / "v.mp4", width=W, height=H)
  with pytest.raises(FileNotFoundError):
    render.render_imitation(tmp_path / "no_run", "trot_straight", tmp_path / "v.mp4")
  with pytest.raises(ValueError, match="seconds must be > 0"):
    render.render_imitation(run_dir, "trot_straight", tmp_path / "v.mp4", seconds=0)
  argv = ["render", str(tmp_path / "no_run"), "--clip", "trot_straight", "--out", str(tmp_path / "v.mp4")]
  assert cli.main(argv) == 2
  assert "vqloco render: error:" in capsys.readouterr().err
  assert not (tmp_path / "v.mp4").exists()


def test_cli_render_writes_the_video(gl, run_dir, tmp_path, capsys):
  out = tmp_path / "cli.gif"
  argv = ["render", str(run_dir), "--clip", "walk_straight", "--out", str(out),
          "--seconds", str(STEPS / 30), "--width", str(W), "--height", str(H), "--ghost", "beside",
          "--no-shadows"]
  assert cli.main(argv) == 0
  assert render.read_video(out).shape == (STEPS, H, W, 3)
  assert f"wrote {out}" in capsys.readouterr().out


def test_robot_model_of_the_render_scene_matches_the_sim(robot):
  """The restyled render model keeps the sim's bodies and qpos layout (poses transfer unchanged)."""
  model = render.make_render_model(W, H)
  assert model.nq == robot.model.nq and model.nbody == robot.model.nbody
  assert robot_lib.make_robot(model).root_qpos_adr == robot.root_qpos_adr
  assert model.mat_reflectance.max() == 0.0 and model.vis.global_.offwidth >= W


def test_mujoco_gl_default_only_without_display_or_user_setting(monkeypatch):
  from vqloco import _runtime

  monkeypatch.delitem(sys.modules, "mujoco")  # as before mujoco's first import (restored afterwards)
  for var in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY"):
    monkeypatch.delenv(var, raising=False)
  monkeypatch.setattr(_runtime.platform, "system", lambda: "Linux")
  fake = (("egl", (("libvqloco_missing.so",),)), ("osmesa", (("libc.so.6",),)))  # only "osmesa" loads
  monkeypatch.setattr(_runtime, "HEADLESS_GL_BACKENDS", fake)
  assert _runtime.default_mujoco_gl() == "osmesa"
  monkeypatch.setenv("DISPLAY", ":0")
  _runtime.configure_mujoco_gl()
  assert "MUJOCO_GL" not in os.environ  # a display: MuJoCo's own default (GLFW)
  monkeypatch.delenv("DISPLAY")
  _runtime.configure_mujoco_gl()
  assert os.environ["MUJOCO_GL"] == "osmesa"
  monkeypatch.setenv("MUJOCO_GL", "glfw")
  _runtime.configure_mujoco_gl()
  assert os.environ["MUJOCO_GL"] == "glfw"  # the user's choice is kept
  monkeypatch.delenv("MUJOCO_GL")
  monkeypatch.setattr(_runtime, "HEADLESS_GL_BACKENDS", fake[:1])
  _runtime.configure_mujoco_gl()
  assert "MUJOCO_GL" not in os.environ  # nothing loads: leave it unset


def test_camera_follows_the_chosen_target(gl, robot):
  """Ghost 3 m ahead of the robot: following the robot shows the dark robot, following the ghost does not."""
  home = robot.home_qpos[None]
  ahead = home.copy()
  ahead[0, robot.root_qpos_adr] += 3.0

  def dark_fraction(target: str) -> float:
    f = render.render_frames(home, ahead, width=W, height=H, camera=render.CameraConfig(target=target))
    return float((f[0].max(axis=-1) < 60).mean())  # robot pixels (the floor and the ghost are light)

  assert dark_fraction("robot") > 0.02 and dark_fraction("reference") < 0.2 * dark_fraction("robot")
  with pytest.raises(ValueError, match="CameraConfig.target"):
    render.CameraConfig(target="sky")
