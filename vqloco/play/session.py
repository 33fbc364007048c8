"""One robot played live: the exported policy in native MuJoCo, driven by a stick marker or a clip.

A :class:`PlaySession` owns the simulation (vqloco.sim2sim.native, one robot, one thread) and the policy's
control loop (vqloco.deploy.controller) and advances one control step per :meth:`PlaySession.step`; the web
page (vqloco.play.app) only moves the marker, presses buttons and draws. Stage 2: the marker's horizontal
velocity and height become the command through vqloco.commands.live (the paper's stick); the keyboard moves
the marker at a set velocity. Stage 1: the robot tracks a clip of the export from its first frame, the
reference pose alongside as a ghost.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from vqloco import fileio
from vqloco.commands import live as live_lib
from vqloco.commands import stick as stick_lib
from vqloco.deploy import frames
from vqloco.deploy.bundle import ExportedPolicy
from vqloco.deploy.controller import Controller, clip_task, command_task
from vqloco.motion.clip import GAITS
from vqloco.sim2sim import native, rollout

RUN_SPEED = 1.5  # m/s: commanded speeds from here on are shown as "run" (the Fig. 9 grid's walk/run split)
CSV_COLUMNS = ("time_s", "marker_x", "marker_y", "marker_z", "cmd_direction_rad", "cmd_speed", "cmd_height",
               "root_x", "root_y", "root_z", "heading_rad", "vx", "vy", "speed", "code", "fell")


@dataclasses.dataclass(frozen=True)
class PlayConfig:
  """Keyboard steps and buttons of a play.

  Attributes:
    speed_step: marker speed change per key press, m/s.
    turn_step_deg: marker heading change per key press, deg.
    max_speed: marker speed limit, m/s.
    push_force: the push button's force, N (random horizontal direction).
    push_duration_s: how long a push lasts, s.
    slow_motion: wall-clock slowdown factor of slow motion (< 1: slower).
    marker_heights: marker heights of the sit / walk / jump keys, m.
    fall_height: the robot counts as fallen below this root height, m.
  """

  speed_step: float = 0.25
  turn_step_deg: float = 22.5
  max_speed: float = 3.0
  push_force: float = 10.0
  push_duration_s: float = 0.2
  slow_motion: float = 0.25
  marker_heights: tuple[float, float, float] = (stick_lib.SIT_Z, stick_lib.WALK_Z, stick_lib.JUMP_Z)
  fall_height: float = 0.12


class PlaySession:
  """The live simulation of one robot (module docstring)."""

  def __init__(self, exported: ExportedPolicy, config: PlayConfig | None = None, clip: str | None = None,
               friction: float = 1.0):
    self.exported, self.config = exported, config or PlayConfig()
    self.stage = exported.spec.stage
    self.dt = exported.spec.control_dt
    self.sim = native.NativeSim(1, native.NativeConfig(threads=1, friction=friction), exported.spec.pd, self.dt)
    self.controller = Controller(exported, 1)
    self.stick = live_lib.LiveStick(stick_lib.StickConfig(control_dt=self.dt), np.zeros(3))
    self.clip_name = clip if clip is not None else (exported.reference.names[0] if self.stage == 1 else None)
    self.recording: list[dict[str, float]] | None = None
    self.recorded_qpos: list[np.ndarray] = []
    self.reset()

  # ------------------------------------------------------------------------------------ controls

  @property
  def clip(self):
    return None if self.stage == 2 else self.exported.reference[self.clip_name]

  def reset(self) -> None:
    """The robot back at the start (home pose at the origin, or the clip's first frame), marker at rest."""
    if self.stage == 1:
      qpos, qvel = rollout.reference_start(self.sim, [self.clip])
    else:
      qpos, qvel = rollout.home_start(self.sim, np.zeros(1))
    self.sim.reset(qpos, qvel)
    self.set_friction(self.friction if hasattr(self, "friction") else self.sim.friction[0])
    self.step_count, self.push_steps_left, self.fell = 0, 0, False
    root = qpos[0, self.sim.robot.root_qpos_adr : self.sim.robot.root_qpos_adr + 3]
    self.marker = np.array([root[0] + 0.6, root[1], self.config.marker_heights[1]])
    self.marker_heading, self.marker_speed = 0.0, 0.0
    self.stick.reset(self.marker)
    self.command = self.stick.command
    true, _ = self.sim.measure()
    self.controller.reset(true)
    self.code = -1

  def set_clip(self, name: str) -> None:
    """Stage 1: track clip ``name`` from its first frame (ValueError for an unknown clip)."""
    self.exported.reference[name]  # noqa: B018  (raises for an unknown name)
    self.clip_name = name
    self.reset()

  def set_friction(self, friction: float) -> None:
    """Floor friction of the simulation (MuJoCo's max rule with the feet's 0.8)."""
    self.friction = float(friction)
    self.sim.batch.expand("geom_friction")[:, self.sim.robot.floor_geom_id, 0] = self.friction

  def push(self, rng: np.random.Generator | None = None) -> np.ndarray:
    """Starts a push of ``config.push_force`` N in a random horizontal direction; returns the force [3]."""
    angle = (rng or np.random.default_rng()).uniform(0.0, 2.0 * math.pi)
    self.push_force = self.config.push_force * np.array([math.cos(angle), math.sin(angle), 0.0])
    self.push_steps_left = max(1, int(round(self.config.push_duration_s / self.dt)))
    return self.push_force

  def key(self, name: str) -> None:
    """A keyboard command: ``forward``, ``back`` (marker speed ±), ``left``, ``right`` (marker heading ±),
    ``stop``, or ``sit`` / ``walk`` / ``jump`` (marker height)."""
    cfg = self.config
    if name in ("forward", "back"):
      step = cfg.speed_step if name == "forward" else -cfg.speed_step
      self.marker_speed = float(np.clip(self.marker_speed + step, 0.0, cfg.max_speed))
    elif name in ("left", "right"):
      self.marker_heading += math.radians(cfg.turn_step_deg) * (1 if name == "left" else -1)
    elif name == "stop":
      self.marker_speed = 0.0
    elif name in ("sit", "walk", "jump"):
      self.marker[2] = cfg.marker_heights[("sit", "walk", "jump").index(name)]
    else:
      raise ValueError(f"unknown play key {name!r}")

  def drag_marker(self, position: np.ndarray) -> None:
    """The marker dragged to ``position`` [3] (it keeps no keyboard velocity)."""
    self.marker = np.asarray(position, np.float64).copy()
    self.marker_speed = 0.0

  # ------------------------------------------------------------------------------------ stepping

  def step(self) -> dict[str, Any]:
    """Advances one control step; returns :meth:`readout`."""
    heading = self.marker_heading
    self.marker[:2] += self.marker_speed * self.dt * np.array([math.cos(heading), math.sin(heading)])
    self.command = self.stick.update(self.marker)
    true, measured = self.sim.measure()
    if self.stage == 2:
      task = command_task(self.command[None], measured)
    else:
      task = clip_task([self.clip], self.step_count, measured)
    decision = self.controller.step(measured, task)
    self.code = int(decision.code[0])
    trunk = self.sim.robot.trunk_body_id
    if self.push_steps_left > 0:
      self.sim.xfrc[0, trunk, :3] = self.push_force
      self.push_steps_left -= 1
    else:
      self.sim.xfrc[0, trunk, :3] = 0.0
    self.sim.advance(decision.q_target, decision.qd_target)
    self.step_count += 1
    readout = self.readout()
    self.fell = self.fell or readout["height"] < self.config.fall_height or bool(self.sim.failed[0])
    if self.recording is not None:
      self._record(readout)
    return readout

  def readout(self) -> dict[str, Any]:
    """Commanded vs achieved speed, heading and height, the code, the gait, the clip time."""
    r = self.sim.robot
    qpos, qvel = self.sim.qpos[0], self.sim.qvel[0]
    quat = qpos[r.root_qpos_adr + 3 : r.root_qpos_adr + 7]
    velocity = qvel[r.root_qvel_adr : r.root_qvel_adr + 2]
    speed = float(np.hypot(*velocity))
    out = {"time_s": self.step_count * self.dt, "speed": speed, "heading_rad": float(frames.yaw_of_quat(quat)),
           "velocity_direction_rad": float(math.atan2(velocity[1], velocity[0])),
           "height": float(qpos[r.root_qpos_adr + 2]), "root": qpos[r.root_qpos_adr : r.root_qpos_adr + 3].copy(),
           "code": self.code, "fell": self.fell, "marker": self.marker.copy()}
    if self.stage == 2:
      direction, cmd_speed, height = (float(x) for x in self.command)
      names = ("sit", "walk" if cmd_speed < RUN_SPEED else "run", "jump")
      gait = "stand" if cmd_speed < self.stick.config.min_speed and self.stick.height_class == 1 else \
          names[self.stick.height_class]
      out.update(cmd_direction_rad=direction, cmd_speed=cmd_speed, cmd_height=height, gait=gait)
    else:
      clip = self.clip
      k = min(self.step_count, clip.steps)
      _, _, ref_joints = clip.pose(k)
      out.update(clip=clip.name, clip_time_s=k * self.dt, clip_duration_s=clip.duration_s,
                 gait=GAITS[int(clip.gait[k])], cmd_height=float(clip.root_pos[k, 0, 2]),
                 cmd_speed=float(np.hypot(*clip.root_lin_vel[k, :2])),
                 joint_error_rad=float(np.sqrt(np.mean((qpos[r.joint_qpos_adr] - ref_joints) ** 2))))
    return out

  def ghost_qpos(self) -> np.ndarray | None:
    """[nq] the reference pose at the current step (stage 1), or None."""
    if self.stage == 2:
      return None
    r = self.sim.robot
    pos, quat, joints = self.clip.pose(self.step_count)
    qpos = r.home_qpos.copy()
    qpos[r.root_qpos_adr : r.root_qpos_adr + 3], qpos[r.root_qpos_adr + 3 : r.root_qpos_adr + 7] = pos, quat
    qpos[r.joint_qpos_adr] = joints
    return qpos

  # ------------------------------------------------------------------------------------ recording

  def start_recording(self) -> None:
    self.recording, self.recorded_qpos = [], []

  def _record(self, readout: dict[str, Any]) -> None:
    cmd = (readout.get("cmd_direction_rad", float("nan")), readout.get("cmd_speed"), readout.get("cmd_height"))
    velocity = self.sim.qvel[0, self.sim.robot.root_qvel_adr : self.sim.robot.root_qvel_adr + 2]
    values = (readout["time_s"], *readout["marker"], *cmd, *readout["root"], readout["heading_rad"], *velocity,
              readout["speed"], readout["code"], int(readout["fell"]))
    self.recording.append(dict(zip(CSV_COLUMNS, values)))
    self.recorded_qpos.append(self.sim.qpos[0].copy())

  def stop_recording(self, csv_path: str | Path) -> dict[str, Any]:
    """Writes the recorded steps to ``csv_path`` (CSV_COLUMNS); returns ``{"csv", "steps", "qpos"}``."""
    rows, qpos = self.recording or [], np.asarray(self.recorded_qpos)
    self.recording = None
    with fileio.atomic_writer(csv_path, "w") as f:
      writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
      writer.writeheader()
      writer.writerows([{k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()} for row in rows])
    return {"csv": str(csv_path), "steps": len(rows), "qpos": qpos}
