"""vqloco play: the live stick, the session without a page, bad input, and the page in a real Chromium
(Playwright driving Debian's /usr/bin/chromium; skipped with the reason when there is none)."""

from __future__ import annotations

import functools
import math
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

import vqloco  # noqa: F401
from tests.deploy.test_export_sim2sim import exports
from vqloco import cli, play
from vqloco.commands import live, stick
from vqloco.deploy import load_exported
from vqloco.play.session import CSV_COLUMNS, PlaySession

CHROMIUM = "/usr/bin/chromium"
# Flags that render viser's WebGL through SwiftShader headless here (--disable-software-rasterizer breaks it).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def test_live_stick_is_the_recorded_stick_pipeline():
  markers = stick.scripted_markers("stop_and_sit", rate_hz=30.0)
  config = stick.StickConfig()
  offline = stick.stick_commands(markers, config)
  online = live.LiveStick(config, markers[0, 1:])
  commands = np.stack([online.update(m[1:]) for m in markers[1:]])
  np.testing.assert_allclose(commands[:, 2], offline.height[1:])  # the same Schmitt trigger, sample by sample
  # the walk at 1 m/s along +x; the live average trails (no future samples): it settles 4 steps later
  steady = np.convolve(offline.speed[1:] > 0.99, np.ones(5), "same") == 5
  np.testing.assert_allclose(commands[steady, 1], 1.0, atol=0.02)
  np.testing.assert_allclose(commands[steady, 0] % (2 * math.pi), 0.0, atol=0.02)
  assert steady.sum() > 60
  assert commands[-1, 1] == 0.0 and commands[-1, 2] == pytest.approx(0.3)


@functools.lru_cache(maxsize=None)
def _session() -> PlaySession:
  return PlaySession(load_exported(exports()[1]))


def test_session_keys_move_the_marker_and_the_command(tmp_path):
  session = _session()
  session.reset()
  for _ in range(4):
    session.key("forward")  # 1 m/s along +x
  session.start_recording()
  readouts = [session.step() for _ in range(30)]
  assert session.marker[0] == pytest.approx(0.6 + 30 * 1.0 / 30, abs=1e-9)
  assert readouts[-1]["cmd_speed"] == pytest.approx(1.0, abs=0.01) and readouts[-1]["cmd_direction_rad"] == 0.0
  assert readouts[-1]["gait"] == "walk" and 0 <= readouts[-1]["code"] < 256
  obs = session.controller.history.observation(np.zeros((1, 6)))  # the policy saw the command: +x at 1 m/s
  session.key("left"), session.key("left"), session.key("left"), session.key("left")  # 90 deg
  session.key("sit")
  for _ in range(20):
    last = session.step()
  assert last["cmd_height"] == pytest.approx(0.1) and last["gait"] == "sit"
  assert last["cmd_direction_rad"] == pytest.approx(math.pi / 2, abs=0.05)
  info = session.stop_recording(tmp_path / "play.csv")
  lines = (tmp_path / "play.csv").read_text().splitlines()
  assert lines[0].split(",") == list(CSV_COLUMNS) and len(lines) == 51 and info["qpos"].shape == (50, 19)
  assert obs.shape == (1, 132)
  session.reset()
  start = session.marker.copy()
  for k in range(1, 16):  # the marker dragged along +y at 0.6 m/s, then raised above the jump boundary
    session.drag_marker(start + np.array([0.0, 0.6 * k / 30, 0.0]))
    dragged = session.step()
  assert dragged["cmd_direction_rad"] == pytest.approx(math.pi / 2) and dragged["cmd_speed"] == pytest.approx(0.6)
  session.drag_marker(session.marker + np.array([0.0, 0.0, 0.25]))
  assert session.step()["gait"] == "jump"
  session.push(np.random.default_rng(0))
  assert np.linalg.norm(session.push_force) == pytest.approx(10.0) and session.push_steps_left == 6
  session.reset()
  assert session.step_count == 0 and session.marker_speed == 0.0


def test_stage1_session_plays_a_clip_with_its_ghost():
  session = PlaySession(load_exported(exports()[0]), clip="walk_straight")
  for _ in range(10):
    readout = session.step()
  assert readout["clip"] == "walk_straight" and readout["clip_time_s"] == pytest.approx(10 / 30)
  ghost = session.ghost_qpos()
  np.testing.assert_allclose(ghost[7:], session.clip.pose(10)[2])
  session.set_clip("stand")
  assert session.step_count == 0 and session.clip_name == "stand"
  with pytest.raises(ValueError, match="no clip named 'nope'"):
    session.set_clip("nope")


def test_bad_play_input_gives_one_clear_message(tmp_path, capsys):
  stage1_export, stage2_export = exports()
  busy = socket.socket()
  busy.bind(("127.0.0.1", 0))
  busy.listen(1)
  port = busy.getsockname()[1]
  cases = [([str(tmp_path / "missing")], "run directory not found"),
           ([str(stage1_export)], "holds a stage-1 policy; play needs stage 2 here (pass --stage1"),
           ([str(stage2_export), "--port", str(port)], f"port {port} on 127.0.0.1 is in use")]
  try:
    for argv, message in cases:
      assert cli.main(["play", *argv, "--seconds", "1"]) == 2
      err = capsys.readouterr().err.strip()
      assert message in err and err.count("\n") == 0, err
  finally:
    busy.close()


def _browser():
  if not Path(CHROMIUM).is_file():
    pytest.skip(f"no Chromium at {CHROMIUM} (.ci/run installs Debian's chromium as root)")
  try:
    from playwright.sync_api import sync_playwright
  except ImportError:
    pytest.skip("playwright is not installed (pip install playwright)")
  return sync_playwright


def test_play_page_in_chromium_renders_the_robot_and_the_keys_steer_it(tmp_path):
  sync_playwright = _browser()
  from vqloco.play.app import PlayApp

  session = PlaySession(load_exported(exports()[1]))
  app = PlayApp(session, port=_free_port(), record_dir=tmp_path)
  app.start()
  try:
    with sync_playwright() as p:
      browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)  # a fresh profile each launch
      page = browser.new_page(viewport={"width": 960, "height": 640})
      page.goto(app.url)
      page.wait_for_selector("canvas", timeout=60_000)
      page.wait_for_timeout(4000)
      shot = tmp_path / "play.png"
      page.screenshot(path=str(shot))
      pixels = _png_pixels(shot)
      assert pixels.std() > 10 and len(np.unique(pixels.reshape(-1, pixels.shape[-1]), axis=0)) > 50
      start_marker, start_steps, start_time = session.marker.copy(), app.steps_done, time.perf_counter()
      page.mouse.click(480, 320)  # focus the page for its hotkeys
      for _ in range(4):
        page.keyboard.press("ArrowUp")  # +0.25 m/s each, along +x
        page.wait_for_timeout(150)
      page.wait_for_timeout(2500)
      assert session.marker_speed == pytest.approx(1.0)
      assert session.marker[0] - start_marker[0] > 1.0 and abs(session.marker[1] - start_marker[1]) < 1e-6
      assert session.command[1] == pytest.approx(1.0, abs=0.05) and abs(session.command[0]) < 0.05
      rate = (app.steps_done - start_steps) / (time.perf_counter() - start_time)
      # real time with the page connected: one control step costs well under its 33 ms on one core
      assert app.cpu_ms_per_step < 1000 / 30 / 2 and rate > 25.0, (app.cpu_ms_per_step, rate)
      page.keyboard.press("Z")
      page.wait_for_timeout(800)
      assert session.command[2] == pytest.approx(0.1)
      browser.close()
  finally:
    app.stop()


def _png_pixels(path: Path) -> np.ndarray:
  import imageio.v3 as iio

  return np.asarray(iio.imread(path))[..., :3].astype(np.float64)
