"""``vqloco play``: the live robot in a browser (viser: a Python server, a three.js page).

The page shows the simulated robot (its MuJoCo geoms, posed every control step), the floor, the stick
marker (a transform gizmo: drag it on the floor, raise it to jump, lower it to sit; stage 2) or the clip's
reference pose as a light ghost (stage 1), and a panel: readouts (commanded vs achieved speed, heading and
height, the code, the gait, the control rate), buttons (reset, pause, slow motion, push, record), a floor
friction slider and, in stage 1, the clip picker. Keys (viser hotkeys): arrows or W/S/A/D change the marker's
speed and heading, space stops it, Z / X / C set the sit / walk / jump height, R resets, P pauses.

A loop thread advances the session (vqloco.play.session) at the control rate in real time (or slower in
slow motion) and updates the scene; the achieved control rate is measured over the last second.
"""

from __future__ import annotations

import collections
import math
import socket
import threading
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from vqloco.play.session import PlaySession

KEYS = {"arrowup": "forward", "W": "forward", "arrowdown": "back", "S": "back", "arrowleft": "left", "A": "left",
        "arrowright": "right", "D": "right", "space": "stop", "Z": "sit", "X": "walk", "C": "jump"}
ROBOT_RGB, GHOST_RGB, MARKER_RGB = (60, 60, 70), (230, 180, 120), (220, 40, 40)
CAMERA_OFFSET = np.array([-0.7, -0.9, 0.45])  # initial camera position from the robot's root, m
FOLLOW_EVERY = 3  # control steps between camera moves that keep the robot in view


def check_port_free(host: str, port: int) -> None:
  """Raises RuntimeError naming the port when it cannot be bound (viser itself would move to the next one)."""
  with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds: a closing port is free
    try:
      s.bind((host or "0.0.0.0", port))
    except OSError as err:
      raise RuntimeError(f"port {port} on {host} is in use ({err.strerror}); pass another --port") from err


def _robot_geoms(model: mujoco.MjModel) -> list[int]:
  """The robot's drawable geoms: boxes, spheres and cylinders on bodies other than the world."""
  kinds = {int(k) for k in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CYLINDER)}
  return [g for g in range(model.ngeom) if model.geom_bodyid[g] != 0 and int(model.geom_type[g]) in kinds]


def _add_geom(scene: Any, name: str, model: mujoco.MjModel, g: int, color, opacity: float | None):
  """A viser primitive for geom ``g`` at its pose in its body's frame (the parent scene node)."""
  size, kind = model.geom_size[g], int(model.geom_type[g])
  pose = {"position": tuple(model.geom_pos[g]), "wxyz": tuple(model.geom_quat[g])}
  if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
    return scene.add_box(name, color=color, dimensions=tuple(2 * size), opacity=opacity, **pose)
  if kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
    return scene.add_icosphere(name, radius=float(size[0]), color=color, opacity=opacity, **pose)
  return scene.add_cylinder(name, radius=float(size[0]), height=float(2 * size[1]), color=color, opacity=opacity,
                            **pose)


def add_robot(scene: Any, prefix: str, model: mujoco.MjModel, color, opacity: float | None = None) -> dict:
  """The robot as one scene frame per body with its geoms inside: {body id: frame handle} (posing the
  bodies moves the geoms, so a control step sends one pose per body)."""
  geoms = _robot_geoms(model)
  bodies = sorted({int(model.geom_bodyid[g]) for g in geoms})
  frames = {b: scene.add_frame(f"{prefix}/b{b}", show_axes=False) for b in bodies}
  for g in geoms:
    _add_geom(scene, f"{prefix}/b{int(model.geom_bodyid[g])}/g{g}", model, g, color, opacity)
  return frames


class RateMeter:
  """Control steps per wall-clock second over the last ``window_s``."""

  def __init__(self, window_s: float = 1.0):
    self.window_s, self.times, self.first = window_s, collections.deque(), None

  def tick(self) -> None:
    now = time.perf_counter()
    self.first = now if self.first is None else self.first
    self.times.append(now)
    while self.times and now - self.times[0] > self.window_s:
      self.times.popleft()

  @property
  def hz(self) -> float:
    """Ticks in the last ``window_s``, per second (0 until one window has passed since the first tick)."""
    now = time.perf_counter()
    if self.first is None or now - self.first < self.window_s:
      return 0.0
    return sum(1 for t in self.times if now - t <= self.window_s) / self.window_s


class PlayApp:
  """The viser page around a :class:`~vqloco.play.session.PlaySession` (module docstring)."""

  def __init__(self, session: PlaySession, host: str = "127.0.0.1", port: int = 8080,
               record_dir: str | Path = "vqloco_play"):
    import viser  # noqa: PLC0415

    check_port_free(host, port)
    self.session, self.record_dir = session, Path(record_dir)
    self.server = viser.ViserServer(host=host, port=port, verbose=False)
    if self.server.get_port() != port:
      self.server.stop()
      raise RuntimeError(f"port {port} on {host} is in use; pass another --port")
    self.lock = threading.Lock()
    self.paused, self.slow, self.rate = False, False, RateMeter()
    self.steps_done, self.cpu_ms = 0, collections.deque(maxlen=30)
    self.last_files: dict[str, str] = {}
    self._stop = threading.Event()
    self._thread: threading.Thread | None = None
    self._data = mujoco.MjData(session.sim.model)
    self._ghost_data = mujoco.MjData(session.sim.model)
    self._build_scene()
    self._build_gui()
    self._draw()

  @property
  def url(self) -> str:
    return f"http://127.0.0.1:{self.server.get_port()}"

  # ------------------------------------------------------------------------------------ page

  def _build_scene(self) -> None:
    scene, model = self.server.scene, self.session.sim.model
    scene.set_up_direction("+z")
    root = self._root_xyz()
    self.server.initial_camera.position = tuple(root + CAMERA_OFFSET)
    self.server.initial_camera.look_at = tuple(root * np.array([1.0, 1.0, 0.0]) + np.array([0.0, 0.0, 0.25]))
    self._camera_anchor = root.copy()
    scene.add_grid("/floor", width=40.0, height=40.0, cell_size=0.5, section_size=1.0, plane="xy")
    self.robot = add_robot(scene, "/robot", model, ROBOT_RGB)
    self.ghost = {}
    if self.session.stage == 1:
      self.ghost = add_robot(scene, "/ghost", model, GHOST_RGB, 0.35)
      self.marker = None
    else:
      self.marker = scene.add_transform_controls("/stick", scale=0.3, disable_rotations=True,
                                                 position=tuple(self.session.marker))
      self.marker_ball = scene.add_icosphere("/stick/ball", radius=0.04, color=MARKER_RGB)

      @self.marker.on_update
      def _(_event) -> None:
        with self.lock:
          self.session.drag_marker(np.asarray(self.marker.position))

  def _build_gui(self) -> None:
    gui, session = self.server.gui, self.session
    self.readout = gui.add_markdown("starting ...")
    buttons = {"Reset (R)": self.reset, "Pause (P)": self.toggle_pause, "Slow motion": self.toggle_slow,
               "Push": self.push, "Record": self.toggle_record}
    self.buttons = {}
    for label, fn in buttons.items():
      self.buttons[label] = gui.add_button(label)
      self.buttons[label].on_click(lambda _event, fn=fn: fn())
    self.video = gui.add_checkbox("Also render a video", initial_value=False)
    self.follow = gui.add_checkbox("Camera follows the robot", initial_value=True)
    self.friction = gui.add_slider("Floor friction", min=0.3, max=2.0, step=0.05, initial_value=session.friction)

    @self.friction.on_update
    def _(_event) -> None:
      with self.lock:
        session.set_friction(self.friction.value)

    if session.stage == 1:
      self.clip = gui.add_dropdown("Clip", options=tuple(session.exported.reference.names),
                                   initial_value=session.clip_name)

      @self.clip.on_update
      def _(_event) -> None:
        with self.lock:
          session.set_clip(self.clip.value)

    else:
      for hotkey, name in KEYS.items():
        command = gui.add_command(f"stick: {name} ({hotkey})", hotkey=hotkey)
        command.on_trigger(lambda _event, name=name: self.key(name))
    gui.add_command("reset", hotkey="R").on_trigger(lambda _event: self.reset())
    gui.add_command("pause", hotkey="P").on_trigger(lambda _event: self.toggle_pause())

  # ------------------------------------------------------------------------------------ actions

  def key(self, name: str) -> None:
    with self.lock:
      self.session.key(name)

  def reset(self) -> None:
    with self.lock:
      self.session.reset()
      if self.marker is not None:
        self.marker.position = tuple(self.session.marker)

  def toggle_pause(self) -> None:
    self.paused = not self.paused

  def toggle_slow(self) -> None:
    self.slow = not self.slow

  def push(self) -> None:
    with self.lock:
      self.session.push()

  def toggle_record(self) -> None:
    """Starts recording, or stops and writes the CSV (and the video when asked)."""
    with self.lock:
      if self.session.recording is None:
        self.session.start_recording()
        self.buttons["Record"].label = "Stop recording"
        return
      self.record_dir.mkdir(parents=True, exist_ok=True)
      stamp = time.strftime("%Y%m%d_%H%M%S")
      info = self.session.stop_recording(self.record_dir / f"play_{stamp}.csv")
      self.buttons["Record"].label = "Record"
    self.last_files = {"csv": info["csv"]}
    if self.video.value and len(info["qpos"]):
      path = self.record_dir / f"play_{stamp}.mp4"
      threading.Thread(target=self._render_video, args=(info["qpos"], path), daemon=True).start()

  def _render_video(self, qpos: np.ndarray, path: Path) -> None:
    from vqloco import render  # noqa: PLC0415  (offscreen MuJoCo, software GL: seconds per second of play)

    render.render_qpos_sequence(qpos, path, fps=1.0 / self.session.dt)
    self.last_files["video"] = str(path)

  # ------------------------------------------------------------------------------------ loop

  def _pose(self, frames: dict, data: mujoco.MjData, qpos: np.ndarray) -> None:
    data.qpos[:] = qpos
    mujoco.mj_kinematics(self.session.sim.model, data)
    for body, handle in frames.items():
      handle.position, handle.wxyz = tuple(data.xpos[body]), tuple(data.xquat[body])

  def _root_xyz(self) -> np.ndarray:
    r = self.session.sim.robot.root_qpos_adr
    return self.session.sim.qpos[0, r : r + 3].copy()

  def _follow(self) -> None:
    """Shifts every client's camera by the robot's horizontal displacement (the user's view angle stays)."""
    root = self._root_xyz()
    shift = (root - self._camera_anchor) * np.array([1.0, 1.0, 0.0])
    self._camera_anchor = root
    if not self.follow.value or not np.any(shift):
      return
    for client in self.server.get_clients().values():
      client.camera.position = tuple(np.asarray(client.camera.position) + shift)
      client.camera.look_at = tuple(np.asarray(client.camera.look_at) + shift)

  def _draw(self, readout: dict[str, Any] | None = None) -> None:
    session = self.session
    if readout is not None and self.steps_done % FOLLOW_EVERY == 0:
      self._follow()
    with self.server.atomic():
      self._pose(self.robot, self._data, session.sim.qpos[0])
      ghost = session.ghost_qpos()
      if ghost is not None:
        self._pose(self.ghost, self._ghost_data, ghost)
      if self.marker is not None:
        self.marker.position = tuple(session.marker)
    if readout is not None and self.steps_done % 6 == 0:
      self.readout.content = self.format_readout(readout)

  def format_readout(self, r: dict[str, Any]) -> str:
    mode = "slow motion" if self.slow else "real time"
    lines = [f"**{'paused' if self.paused else mode}**, control {self.rate.hz:.1f} Hz "
             f"({self.cpu_ms_per_step:.1f} ms CPU per step), t = {r['time_s']:.1f} s"
             + (" — **fell** (Reset)" if r["fell"] else "")]
    if self.session.stage == 2:
      lines.append(f"speed: commanded {r['cmd_speed']:.2f}, achieved {r['speed']:.2f} m/s")
      lines.append(f"heading: commanded {math.degrees(r['cmd_direction_rad']):.0f}°, velocity "
                   f"{math.degrees(r['velocity_direction_rad']):.0f}°, facing {math.degrees(r['heading_rad']):.0f}°")
    else:
      lines.append(f"clip {r['clip']}: {r['clip_time_s']:.1f} / {r['clip_duration_s']:.1f} s, joint error "
                   f"{r['joint_error_rad']:.3f} rad")
      lines.append(f"speed: reference {r['cmd_speed']:.2f}, achieved {r['speed']:.2f} m/s")
    lines.append(f"height: target {r['cmd_height']:.2f}, achieved {r['height']:.2f} m")
    lines.append(f"code {r['code']}, gait **{r['gait']}**")
    if self.last_files:
      lines.append("wrote " + ", ".join(self.last_files.values()))
    return "  \n".join(lines)

  def step_once(self) -> dict[str, Any]:
    """One control step and a scene update (the loop's body); its CPU time goes into ``cpu_ms``."""
    cpu = time.thread_time()
    with self.lock:
      readout = self.session.step()
    self.steps_done += 1
    self.rate.tick()
    self._draw(readout)
    self.cpu_ms.append(1e3 * (time.thread_time() - cpu))
    return readout

  @property
  def cpu_ms_per_step(self) -> float:
    """Mean CPU time of the last 30 control steps (simulation, policy, scene update), ms on one core."""
    return float(np.mean(self.cpu_ms)) if self.cpu_ms else 0.0

  def run(self, seconds: float | None = None) -> None:
    """Runs the real-time loop in this thread until :meth:`stop` (or for ``seconds`` of wall time)."""
    start = next_time = time.perf_counter()
    while not self._stop.is_set() and (seconds is None or time.perf_counter() - start < seconds):
      period = self.session.dt / (self.session.config.slow_motion if self.slow else 1.0)
      if not self.paused:
        self.step_once()
      next_time = max(next_time + period, time.perf_counter() - period)  # no catch-up burst after a stall
      time.sleep(max(0.0, next_time - time.perf_counter()))

  def start(self) -> None:
    """Runs the loop in a background thread."""
    self._thread = threading.Thread(target=self.run, daemon=True)
    self._thread.start()

  def stop(self) -> None:
    self._stop.set()
    if self._thread is not None:
      self._thread.join(timeout=5.0)
    self.server.stop()
