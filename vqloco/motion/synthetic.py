"""Procedural dog keypoints: a Labrador-sized skeleton that stands, walks, trots, gallops, jumps and sits.

The generator writes the 27 dog_mocap keypoints (:data:`~vqloco.motion.keypoints.DOG_MOCAP_KEYPOINTS`,
Z up, 60 fps) so that its clips go through exactly the retargeting pipeline of real mocap. A clip is a
list of blocks (stand, path, jump, sit) that continue each other's position, heading, speed and gait
phase. Paths are straight lines, circles and rounded squares given as (length, curvature, speed limit)
pieces; the speed along them obeys acceleration limits (a forward and a backward pass).

Gait model (dog units: metres, seconds; h = leg-root height, g = 9.81 m/s^2):

* Stride length from dynamic similarity: lambda / h = 2.3 (v^2 / g h)^0.3 (Alexander & Jayes 1983,
  J. Zool. 201:135; Alexander 1984, Int. J. Robotics Res. 3(2):49). Stride frequency f = v / lambda rises
  steeply at a walk and slowly at a gallop, as Heglund & Taylor (1988, J. Exp. Biol. 138:301) measured.
  Cross-check: at the trot-gallop switch (3.2 m/s here) it gives 2.5 Hz; Heglund, Taylor & McMahon's
  (1974, Science 186:1112) 269 M^-0.14 strides/min gives 2.8 Hz for a 30 kg dog.
* Duty factor falling with speed: about 0.75-0.6 at a walk, 0.5-0.4 at a trot and 0.35-0.24 at a
  gallop. Footfall phases: lateral-sequence walk, diagonal trot, rotary gallop with two short suspensions
  per stride (dog values of Maes et al. 2008, J. Exp. Biol. 211:138; Hildebrand 1977). The gait switches
  with speed near Froude numbers 0.5 (walk-trot) and 2.5 (trot-gallop) (Alexander 1984).
* Stance feet stay where they touched down: each footprint is the leg's standing position at
  mid-stance. Swing toes blend from the world path between footprints into a body-fixed tucked pose.
* Jumps: crouch and push with all feet down, ballistic flight of the leg-root centre (z'' = -g), landing
  with all feet down (running jumps: a gathering step first; the landing is short enough, and the stride
  clock set, for the gait to resume without a hop). 22 jumps over four recipes.
* Sit (:class:`SitPose`): the hind paws step back and the front paws forward, the trunk sinks and pitches
  nose-up ~0.6 rad; on the robot: trunk ~0.16 m high, hind legs folded, front legs reaching forward.

The skeleton's layout is the dog_mocap dog's, scaled by ``DogSkeleton.scale`` (1.05: Labrador-sized, leg
roots ~0.41 m high, 0.46 m apart); its leg-to-body proportions (span / leg-root height ~1.14) differ
from the robot's (0.39 / 0.32 ~1.21).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Sequence

import numpy as np

from vqloco.motion import keypoints as kp_lib

GAIT_INDEX = {"stand": 0, "walk": 1, "run": 2, "jump": 3, "sit": 4}  # vqloco.motion.clip.GAITS
FPS = 60.0
GRAVITY = 9.81

# Footfall phase offsets (fraction of a stride at which each leg touches down), legs FR, FL, HR, HL. The
# representatives are chosen so that linear blends between neighbouring gaits stay monotonic.
WALK_OFFSETS = np.array([0.75, 0.25, 0.5, 0.0])  # lateral sequence: HL, FL, HR, FR
TROT_OFFSETS = np.array([1.0, 0.5, 0.5, 0.0])  # diagonal pairs FR+HL, FL+HR
GALLOP_OFFSETS = np.array([0.5, 0.6, 0.1, 0.0])  # rotary: HL, HR, FR, FL


@dataclasses.dataclass(frozen=True)
class DogSkeleton:
  """The generated dog. Lengths in metres before ``scale``; body frame x forward, y left, z up, origin
  at the centre of the four leg roots (the layout is the dog_mocap dog's, symmetrised).

  Attributes:
    scale: size relative to the dog_mocap dog.
    leg_root_height: standing height of the leg roots above the floor.
    half_span: leg roots at x = +-half_span.
    front_half_width, hind_half_width: leg roots at y = +-these.
    front_bones: shoulder offset, upper arm, forearm, paw lengths (keypoints 6-10).
    hind_bones: thigh, shank, metatarsus lengths (keypoints 16-19).
  """

  scale: float = 1.05
  leg_root_height: float = 0.386
  half_span: float = 0.22
  front_half_width: float = 0.043
  hind_half_width: float = 0.048
  front_bones: tuple[float, ...] = (0.080, 0.152, 0.178, 0.072)
  hind_bones: tuple[float, ...] = (0.160, 0.180, 0.108)

  def leg_roots(self) -> np.ndarray:
    """[4, 3] leg roots in the body frame, legs FR, FL, HR, HL, m."""
    x, wf, wh = self.half_span, self.front_half_width, self.hind_half_width
    return self.scale * np.array([[x, -wf, 0.0], [x, wf, 0.0], [-x, -wh, 0.0], [-x, wh, 0.0]])

  def neutral_toes(self) -> np.ndarray:
    """[4, 3] standing toe positions in the body frame (toes slightly inside the roots, on the floor)."""
    toes = self.leg_roots() * np.array([1.0, 0.6, 0.0])
    toes[:, 2] = -self.height
    return toes

  @property
  def height(self) -> float:
    return self.scale * self.leg_root_height


# Head, spine and tail keypoints in the body frame (dog_mocap medians, symmetrised), before scale.
_AXIAL = {
    "pelvis": (-0.16, 0.0, 0.075), "spine": (-0.16, 0.0, 0.075), "chest": (0.02, 0.0, 0.03),
    "neck": (0.245, 0.0, 0.035), "head": (0.37, 0.0, 0.09), "head_end": (0.51, 0.0, 0.11),
    "tail": (-0.23, 0.0, 0.07), "tail1": (-0.31, 0.0, -0.01), "tail_end": (-0.37, 0.0, -0.09),
}  # fmt: skip


# ------------------------------------------------------------------------------------------- gait model


def _ramp(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
  return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def gait_weights(speed: np.ndarray) -> np.ndarray:
  """[T, 3] blend weights of (walk, trot, gallop) at dog speeds [T] m/s."""
  trot, gallop = _ramp(speed, 1.3, 1.7), _ramp(speed, 3.0, 3.4)
  return np.stack([1 - trot, trot * (1 - gallop), gallop], axis=-1)


def stride_frequency(speed: np.ndarray, height: float, minimum: float = 1.2) -> np.ndarray:
  """[T] stride frequency, Hz: f = v / lambda with lambda = 2.3 h (v^2 / g h)^0.3 (Alexander & Jayes),
  at least ``minimum`` while moving (a dog starting or stopping steps at a normal rate with short
  strides) and 0 below 0.05 m/s."""
  v = np.maximum(speed, 1e-6)
  f = v / (2.3 * height * (v * v / (GRAVITY * height)) ** 0.3)
  return np.where(speed < 0.05, 0.0, np.maximum(f, minimum))


def duty_factor(speed: np.ndarray) -> np.ndarray:
  """[T] fraction of a stride each foot is down; 1 (all feet planted) below 0.05 m/s."""
  knots_v = [0.05, 0.3, 1.3, 1.7, 3.0, 3.4, 6.0]
  knots_b = [1.0, 0.75, 0.6, 0.5, 0.4, 0.35, 0.24]
  return np.interp(speed, knots_v, knots_b)


# ------------------------------------------------------------------------------------------- blocks


class Motion(NamedTuple):
  """Body motion of a clip, per frame: centre [T, 3] m, yaw/pitch/roll [T] rad (pitch nose-up > 0),
  speed [T] m/s, phase [T] strides, forced [T, 4] contacts (-1: by gait phase, 0: off, 1: down),
  tuck [T, 4, 3] extra body-frame toe lift at mid-swing, m, gait [T] int labels, toe_offset [T, 4, 3]
  heading-frame shift of each toe's standing position (footprints), m, step_lift [T] > 0 where swing toes
  step straight between footprints, lifted by this much, m (posture steps; 0: the gait swing)."""

  centre: np.ndarray
  yaw: np.ndarray
  pitch: np.ndarray
  roll: np.ndarray
  speed: np.ndarray
  phase: np.ndarray
  forced: np.ndarray
  tuck: np.ndarray
  gait: np.ndarray
  toe_offset: np.ndarray
  step_lift: np.ndarray


def _motion(n: int, state: Motion, **fields) -> Motion:
  """A block of ``n`` frames continuing ``state`` (its last frame): unspecified fields held."""
  last = {k: v[-1] for k, v in state._asdict().items()}
  out = {k: np.repeat(np.asarray(last[k])[None], n, axis=0) for k in Motion._fields}
  out["forced"] = np.full((n, 4), -1)
  out["tuck"] = np.zeros((n, 4, 3))
  out["step_lift"] = np.zeros(n)
  out.update(fields)
  return Motion(**out)


def _start(skeleton: DogSkeleton) -> Motion:
  z, feet = np.zeros(1), np.zeros((1, 4, 3))
  return Motion(np.array([[0.0, 0.0, skeleton.height]]), z, z, z, z, z, np.ones((1, 4)), feet, z.astype(int), feet, z)


def stand(state: Motion, duration: float, rng: np.random.Generator) -> Motion:
  """All feet planted, a gentle weight shift (about 1 cm) and head-level sway."""
  n = int(round(duration * FPS))
  t = np.arange(1, n + 1) / FPS
  w = 2 * np.pi * rng.uniform(0.3, 0.5)
  centre = state.centre[-1] + np.outer(np.sin(w * t), [0.0, 0.0, 0.006]) + np.outer(np.sin(0.5 * w * t), [0.008, 0.004, 0.0])
  return _motion(n, state, centre=centre, speed=np.zeros(n), forced=np.ones((n, 4)), gait=np.full(n, GAIT_INDEX["stand"]))


def path(
    state: Motion,
    pieces: Sequence[tuple[float, float, float]],
    skeleton: DogSkeleton,
    end_speed: float = 0.0,
    accel: tuple[float, float] = (1.5, 2.5),
) -> Motion:
  """Locomotion along (length m, curvature 1/m, speed limit m/s) pieces, gait chosen by speed.

  The speed profile is the fastest one within the piece limits and the (speed-up, slow-down)
  accelerations, from the state's speed to ``end_speed``.
  """
  ds = 0.005
  lengths = np.array([p[0] for p in pieces])
  s = np.arange(0.0, lengths.sum() + ds / 2, ds)
  piece = np.minimum(np.searchsorted(np.cumsum(lengths), s, side="right"), len(pieces) - 1)
  kappa, vmax = np.array([p[1] for p in pieces])[piece], np.array([p[2] for p in pieces])[piece]
  v = vmax.copy()
  v[0], v[-1] = min(v[0], state.speed[-1]), min(v[-1], end_speed)
  for k in range(1, len(v)):
    v[k] = min(v[k], np.sqrt(v[k - 1] ** 2 + 2 * accel[0] * ds))
  for k in range(len(v) - 2, -1, -1):
    v[k] = min(v[k], np.sqrt(v[k + 1] ** 2 + 2 * accel[1] * ds))
  t = np.concatenate([[0.0], np.cumsum(ds / np.maximum(0.5 * (v[1:] + v[:-1]), 1e-3))])
  yaw = state.yaw[-1] + np.concatenate([[0.0], np.cumsum(kappa[:-1] * ds)])
  xy = state.centre[-1, :2] + np.concatenate([[[0.0, 0.0]], np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], -1)[:-1] * ds, 0)])
  frames = np.arange(1, int(t[-1] * FPS) + 1) / FPS
  si = np.interp(frames, t, s)
  speed = np.interp(si, s, v)
  yaw_rate = speed * np.interp(si, s, kappa)
  return _locomotion(state, np.stack([np.interp(si, s, xy[:, 0]), np.interp(si, s, xy[:, 1])], -1), np.interp(si, s, yaw), speed, yaw_rate, skeleton)


def _locomotion(state, xy, yaw, speed, yaw_rate, skeleton: DogSkeleton) -> Motion:
  """Body height, bounce, pitch and roll of locomotion; gait phase and labels by speed."""
  n, h = len(speed), skeleton.height
  freq = stride_frequency(speed, h)
  phase = state.phase[-1] + np.cumsum(freq) / FPS
  w = gait_weights(speed)
  cycle = 2 * np.pi * phase
  bounce = w @ np.array([0.006, 0.012, 0.0]) * np.cos(2 * cycle) + w[:, 2] * 0.02 * np.cos(cycle)
  moving = _ramp(speed, 0.1, 0.5)
  z = h - 0.03 * _ramp(speed, 2.0, 5.5) + moving * bounce
  pitch = w[:, 2] * 0.07 * np.sin(cycle) * moving
  roll = -0.6 * np.arctan(speed * yaw_rate / GRAVITY)
  gait = np.where(speed < 0.2, GAIT_INDEX["stand"], np.where(w[:, 0] > 0.5, GAIT_INDEX["walk"], GAIT_INDEX["run"]))
  centre = np.concatenate([xy, z[:, None]], axis=-1)
  return _motion(n, state, centre=centre, yaw=yaw, pitch=pitch, roll=roll, speed=speed, phase=phase, gait=gait)


def _hermite(p0: float, v0: float, p1: float, v1: float, n: int, duration: float) -> np.ndarray:
  """[n] cubic Hermite samples at times duration * (1..n) / n from (p0, v0) to (p1, v1)."""
  u = np.arange(1, n + 1) / n
  h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
  return h00 * p0 + h10 * duration * v0 + h01 * p1 + h11 * duration * v1


def jump(
    state: Motion, skeleton: DogSkeleton, rise: float = 0.2, crouch: float = 0.08, push: float = 0.25, land: float = 0.3
) -> Motion:
  """A jump along the current heading at the current speed: crouch and push with all feet down, a
  ballistic flight raising the leg-root centre by ``rise`` m above take-off, then landing and recovery."""
  h, speed, yaw = skeleton.height, float(state.speed[-1]), float(state.yaw[-1])
  takeoff, vz = h + 0.02, np.sqrt(2 * GRAVITY * rise)
  n_push, n_fly, n_land = int(round(push * FPS)), int(round(2 * vz / GRAVITY * FPS)), int(round(land * FPS))
  a, b = int(0.6 * n_push), int(0.6 * n_land)
  tau = np.arange(1, n_fly + 1) / FPS
  z = np.concatenate([
      _hermite(state.centre[-1, 2], 0.0, h - crouch, 0.0, a, a / FPS),
      _hermite(h - crouch, 0.0, takeoff, vz, n_push - a, (n_push - a) / FPS),
      takeoff + vz * tau - 0.5 * GRAVITY * tau**2,
      _hermite(takeoff + vz * tau[-1] - 0.5 * GRAVITY * tau[-1] ** 2, vz - GRAVITY * tau[-1], h - 0.8 * crouch, 0.0, b, b / FPS),
      _hermite(h - 0.8 * crouch, 0.0, h, 0.0, n_land - b, (n_land - b) / FPS),
  ])  # fmt: skip
  n = len(z)
  step = np.arange(1, n + 1) * speed / FPS
  xy = state.centre[-1, :2] + np.outer(step, [np.cos(yaw), np.sin(yaw)])
  forced = np.ones((n, 4))
  forced[n_push : n_push + n_fly] = 0
  if speed > 0.05:  # a running jump starts with a gathering step (fronts, then hinds): fresh footprints;
    forced[:4, :2], forced[:4, 2:], forced[4:8, 2:] = 0, -1, 0  # hinds keep their gait until they step
  pitch = np.zeros(n)
  pitch[:n_push] = 0.1 * _ramp(np.arange(n_push), a, n_push)
  pitch[n_push : n_push + n_fly] = 0.1 - 0.2 * np.arange(n_fly) / n_fly
  pitch[n_push + n_fly :] = -0.1 * (1 - _ramp(np.arange(n_land), 0, n_land))
  tuck = np.zeros((n, 4, 3))
  tuck[n_push : n_push + n_fly] = np.array([[0.1, 0, 0.16], [0.1, 0, 0.16], [-0.1, 0, 0.14], [-0.1, 0, 0.14]])
  return _motion(
      n, state, centre=np.concatenate([xy, z[:, None]], -1), speed=np.full(n, speed), pitch=pitch,
      phase=_jump_phase(float(state.phase[-1]), speed, h, n), forced=forced, tuck=tuck,
      gait=np.full(n, GAIT_INDEX["jump"]), roll=np.zeros(n),
  )  # fmt: skip


def _jump_phase(start: float, speed: float, height: float, n: int, settle: int = 8) -> np.ndarray:
  """[n] gait phase through a jump, strides: the stride clock runs on, and after the gathering step
  (``settle`` frames) it is advanced so that the landing ends with FR 0.15 strides before touch-down:
  the legs the gait has in swing then land at once and the planted ones lift, instead of all four lifting
  together a few frames after landing (a hop)."""
  phase = start + np.cumsum(stride_frequency(np.full(n, speed), height)) / FPS
  offsets = gait_weights(np.array([speed]))[0] @ np.stack([WALK_OFFSETS, TROT_OFFSETS, GALLOP_OFFSETS])
  advance = np.mod(offsets[0] - 0.15 - phase[-1], 1.0) if speed > 0.05 else 0.0
  return phase + advance * _ramp(np.arange(n), settle, n - 1)


@dataclasses.dataclass(frozen=True)
class SitPose:
  """The held pose of :func:`sit` (dog units: m, rad).

  The leg-root centre sinks to ``height`` and the trunk pitches nose-up by ``pitch``; the front legs
  reach forward nearly straight and the hind legs fold with the paws just behind the rump. Sized so that
  the retargeted robot sits with its trunk at ~0.16 m (its backward-bending knees allow no lower hips
  with the feet under them, see tests/motion/test_retarget.py).

  Attributes:
    height: leg-root centre height above the floor.
    pitch: trunk pitch, nose up.
    shift: forward move of the leg-root centre.
    front_reach: front toe distance from its leg root, as a fraction of the front leg's length.
    hind_behind: hind toes behind the hind leg roots (heading frame).
  """

  height: float = 0.205
  pitch: float = 0.6
  shift: float = 0.06
  front_reach: float = 0.98
  hind_behind: float = 0.235

  def toe_offsets(self, skeleton: DogSkeleton) -> np.ndarray:
    """[4, 3] heading-frame toe positions of the pose minus the standing ones, about the (moved) centre, m."""
    roots = skeleton.leg_roots()
    root_x = roots[:, 0] * np.cos(self.pitch)
    root_z = self.height + roots[:, 0] * np.sin(self.pitch)
    front = self.front_reach * skeleton.scale * sum(skeleton.front_bones)
    reach = np.sqrt(np.maximum(front**2 - root_z[:2] ** 2, 0.0))
    out = np.zeros((4, 3))
    out[:, 0] = root_x + np.concatenate([reach, [-self.hind_behind] * 2]) - skeleton.neutral_toes()[:, 0]
    return out


# Fractions of the sit-down time in which each leg steps to its sitting footprint (HR, HL back first, while
# the hips are still high; then FR, FL forward); the body moves from SIT_BODY_START on. Standing up
# replays sitting down backwards.
SIT_STEPS = {2: (0.02, 0.2), 3: (0.22, 0.4), 0: (0.42, 0.64), 1: (0.66, 0.88)}
SIT_BODY_START = 0.1


def _sit_frames(state: Motion, u: np.ndarray, pose: SitPose, skeleton: DogSkeleton) -> Motion:
  """Frames of the sitting motion at progress ``u`` [n] (0: standing as ``state``, 1: sitting)."""
  n, yaw = len(u), float(state.yaw[-1])
  heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
  s = _smoothstep01((u - SIT_BODY_START) / (1 - SIT_BODY_START))
  start = state.centre[-1]
  centre = start + np.outer(s, pose.shift * heading + [0.0, 0.0, pose.height - start[2]])
  forced, steps = np.ones((n, 4)), np.zeros((n, 4))
  for leg, (a, b) in SIT_STEPS.items():
    forced[(u > a) & (u < b), leg] = 0
    steps[:, leg] = _smoothstep01((u - a) / (b - a))
  return _motion(
      n, state, centre=centre, pitch=pose.pitch * s, speed=np.zeros(n), roll=np.zeros(n), forced=forced,
      toe_offset=steps[..., None] * pose.toe_offsets(skeleton), step_lift=np.full(n, 0.06),
      gait=np.full(n, GAIT_INDEX["sit"]),
  )  # fmt: skip


def _smoothstep01(x: np.ndarray) -> np.ndarray:
  x = np.clip(x, 0.0, 1.0)
  return x * x * (3 - 2 * x)


def sit(
    state: Motion, skeleton: DogSkeleton, down: float = 1.8, hold: float = 3.0, up: float = 1.6,
    pose: SitPose = SitPose(),
) -> Motion:  # fmt: skip
  """Sit down into ``pose`` (the hind paws step back, the front paws forward, the trunk sinks and pitches
  up), hold it with all feet planted, and stand up again (the same steps backwards)."""
  n_down, n_hold, n_up = (int(round(d * FPS)) for d in (down, hold, up))
  u = np.concatenate([np.arange(1, n_down + 1) / n_down, np.ones(n_hold), 1 - np.arange(1, n_up + 1) / n_up])
  return _sit_frames(state, u, pose, skeleton)


def concatenate(blocks: Sequence[Motion]) -> Motion:
  """Joins blocks built one after another (each from the previous one's last frame)."""
  return Motion(*(np.concatenate([getattr(b, f) for b in blocks]) for f in Motion._fields))


# ------------------------------------------------------------------------------------------- keypoints


def _rotations(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
  """[T, 3, 3] body-to-world rotations Rz(yaw) Ry(-pitch) Rx(roll) (nose up for pitch > 0)."""
  cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(-pitch), np.sin(-pitch), np.cos(roll), np.sin(roll)
  o, z = np.ones_like(yaw), np.zeros_like(yaw)
  rz = np.stack([np.stack([cy, -sy, z], -1), np.stack([sy, cy, z], -1), np.stack([z, z, o], -1)], -2)
  ry = np.stack([np.stack([cp, z, sp], -1), np.stack([z, o, z], -1), np.stack([-sp, z, cp], -1)], -2)
  rx = np.stack([np.stack([o, z, z], -1), np.stack([z, cr, -sr], -1), np.stack([z, sr, cr], -1)], -2)
  return rz @ ry @ rx


def contacts(motion: Motion, skeleton: DogSkeleton) -> np.ndarray:
  """[T, 4] bool feet down: by gait phase ((phase - offset) mod 1 < duty factor) unless forced."""
  w = gait_weights(motion.speed)
  offsets = w @ np.stack([WALK_OFFSETS, TROT_OFFSETS, GALLOP_OFFSETS])
  down = np.mod(motion.phase[:, None] - offsets, 1.0) < duty_factor(motion.speed)[:, None]
  down = np.where(motion.forced >= 0, motion.forced > 0, down)
  down[[0, -1]] = True  # clips start and end planted
  return np.stack([kp_lib.debounce(down[:, i], 3) for i in range(len(kp_lib.LEGS))], axis=-1)


def _footprints(motion: Motion, down: np.ndarray, skeleton: DogSkeleton) -> np.ndarray:
  """[T, 4, 3] toe positions of stance frames (zeros elsewhere): each stance run planted on the floor
  where the leg's standing position (plus ``motion.toe_offset``) is half a nominal stance after
  touch-down (or mid-run if shorter, or if the run starts forced down)."""
  heading = _rotations(motion.yaw, 0 * motion.yaw, 0 * motion.yaw)
  neutral = skeleton.neutral_toes()
  freq = stride_frequency(motion.speed, skeleton.height)
  half_stance = np.where(freq > 0, 0.5 * duty_factor(motion.speed) / np.maximum(freq, 1e-6) * FPS, np.inf)
  toes = np.zeros((len(down), 4, 3))
  for i in range(len(kp_lib.LEGS)):
    for start, stop in kp_lib.find_runs(down[:, i], True):
      mid = (start + stop - 1) / 2  # forced runs (jump push and landing, sitting) are planted mid-run
      ref = int(mid if motion.forced[start, i] > 0 else min(mid, start + half_stance[start]))
      standing = motion.centre[ref] + heading[ref] @ (neutral[i] + motion.toe_offset[ref, i])
      toes[start:stop, i] = standing * np.array([1.0, 1.0, 0.0])
  return toes


def plan_steps(motion: Motion, skeleton: DogSkeleton, max_offset: float = 0.2, rounds: int = 4):
  """Contacts and footprints with every planted toe within ``max_offset`` (m, horizontal, before scale)
  of the leg's standing position: a toe left further behind (or put further ahead, e.g. while the gait
  phases re-blend) lifts early; forced contacts (jumps, sitting) are kept. Returns (down [T, 4] bool,
  footprints [T, 4, 3])."""
  down = contacts(motion, skeleton)
  heading = _rotations(motion.yaw, 0 * motion.yaw, 0 * motion.yaw)
  standing = motion.centre[:, None] + np.einsum("tij,tkj->tki", heading, skeleton.neutral_toes() + motion.toe_offset)
  for _ in range(rounds):
    prints = _footprints(motion, down, skeleton)
    far = down & (np.linalg.norm((prints - standing)[..., :2], axis=-1) > max_offset * skeleton.scale)
    far &= motion.forced < 0
    if not far.any():
      break
    down = down & ~far
    down[[0, -1]] = True
    down = np.stack([kp_lib.debounce(down[:, i], 3) for i in range(len(kp_lib.LEGS))], axis=-1)
  return down, _footprints(motion, down, skeleton)


def toe_trajectories(motion: Motion, down: np.ndarray, prints: np.ndarray, skeleton: DogSkeleton) -> np.ndarray:
  """[T, 4, 3] toes: planted at their footprints, swinging in between (the world path between
  footprints blended by sin(pi u) into the body-fixed standing pose lifted by a speed-dependent
  clearance plus ``motion.tuck``, and at least 3 cm sin(pi u) above the floor; where
  ``motion.step_lift`` > 0, the world path lifted by step_lift sin(pi u))."""
  rot = _rotations(motion.yaw, motion.pitch, motion.roll)
  clearance = gait_weights(motion.speed) @ np.array([0.05, 0.07, 0.10])
  lifted = skeleton.neutral_toes() + motion.tuck + clearance[:, None, None] * np.array([0.0, 0.0, 1.0])
  body_toes = motion.centre[:, None] + np.einsum("tij,tkj->tki", rot, lifted)
  toes = prints.copy()
  for i in range(len(kp_lib.LEGS)):
    for start, stop in kp_lib.find_runs(down[:, i], False):
      u = ((np.arange(start, stop) - start + 1) / (stop - start + 1))[:, None]
      s = u * u * (3 - 2 * u)
      ground = (1 - s) * prints[start - 1, i] + s * prints[stop, i]
      w = np.sin(np.pi * u)
      toes[start:stop, i] = (1 - w) * ground + w * body_toes[start:stop, i]
      posture = motion.step_lift[start:stop] > 0
      toes[start:stop, i][posture] = ground[posture] + (motion.step_lift[start:stop, None] * w * [0, 0, 1])[posture]
      toes[start:stop, i, 2] = np.maximum(toes[start:stop, i, 2], 0.03 * w[:, 0])  # off the floor
  return toes


def _two_bone(a: np.ndarray, c: np.ndarray, l1: float, l2: float, bend: np.ndarray) -> np.ndarray:
  """[T, 3] middle joint of a two-bone chain from a [T, 3] to c [T, 3], bending towards ``bend`` [T, 3]."""
  d = c - a
  dist = np.clip(np.linalg.norm(d, axis=-1, keepdims=True), abs(l1 - l2) + 1e-4, l1 + l2 - 1e-4)
  u = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
  along = (l1 * l1 - l2 * l2 + dist * dist) / (2 * dist)
  perp = np.sqrt(np.maximum(l1 * l1 - along * along, 0.0))
  w = bend - np.sum(bend * u, axis=-1, keepdims=True) * u
  w /= np.maximum(np.linalg.norm(w, axis=-1, keepdims=True), 1e-9)
  return a + along * u + perp * w


def skeleton_keypoints(motion: Motion, toes: np.ndarray, skeleton: DogSkeleton) -> np.ndarray:
  """[T, 27, 3] keypoints in DOG_MOCAP_KEYPOINTS order: axial points body-fixed, legs by two-bone IK
  (elbows bend backwards, stifles forwards)."""
  rot = _rotations(motion.yaw, motion.pitch, motion.roll)
  world = lambda p: motion.centre + np.einsum("tij,j->ti", rot, np.asarray(p) * skeleton.scale)  # noqa: E731
  out = {name: world(p) for name, p in _AXIAL.items()}
  roots = motion.centre[:, None] + np.einsum("tij,kj->tki", rot, skeleton.leg_roots())
  fwd, up = rot[:, :, 0], rot[:, :, 2]
  s, fb, hb = skeleton.scale, skeleton.front_bones, skeleton.hind_bones
  for i, leg in enumerate(kp_lib.LEGS):
    out[f"{leg}_root"], out[f"{leg}_toe"] = roots[:, i], toes[:, i]
    if leg[0] == "F":
      shoulder = roots[:, i] + s * fb[0] * (0.6 * fwd - 0.8 * up)
      wrist = toes[:, i] + s * fb[3] * (0.96 * up + 0.28 * fwd)
      out[f"{leg}_shoulder"], out[f"{leg}_wrist"] = shoulder, wrist
      out[f"{leg}_elbow"] = _two_bone(shoulder, wrist, s * fb[1], s * fb[2], -fwd)
    else:
      hock = toes[:, i] + s * hb[2] * (0.96 * up - 0.28 * fwd)
      out[f"{leg}_hock"] = hock
      out[f"{leg}_knee"] = _two_bone(roots[:, i], hock, s * hb[0], s * hb[1], fwd)
  return np.stack([out[name] for name in kp_lib.DOG_MOCAP_KEYPOINTS], axis=1)


def make_keypoint_clip(name: str, motion: Motion, skeleton: DogSkeleton, seed: int) -> kp_lib.KeypointClip:
  """Feet, toes and skeleton of ``motion`` as a 60 fps KeypointClip with the generator's gait labels."""
  down, prints = plan_steps(motion, skeleton)
  toes = toe_trajectories(motion, down, prints, skeleton)
  return kp_lib.KeypointClip(
      name=name,
      source=f"synthetic:{name}:seed{seed}",
      fps=FPS,
      positions=skeleton_keypoints(motion, toes, skeleton),
      keypoint_names=kp_lib.DOG_MOCAP_KEYPOINTS,
      gait=motion.gait.astype(np.int8),
  )


# ------------------------------------------------------------------------------------------- recipes


def _square(side: float, corner: float, speed: float, corner_speed: float, turn: float = 1.0) -> list:
  """Pieces of one lap of a square with rounded corners (turn = +1 left, -1 right)."""
  edge, arc = (side - 2 * corner, 0.0, speed), (0.5 * np.pi * corner, turn / corner, corner_speed)
  return [edge, arc] * 4


def _build(recipe: str, rng: np.random.Generator, sk: DogSkeleton) -> list[Motion]:
  """The blocks of ``recipe`` with speeds, radii and durations drawn from ``rng``."""
  m = [_start(sk)]
  add = lambda block: m.append(block)  # noqa: E731
  u = rng.uniform
  turn = rng.choice([-1.0, 1.0])
  if recipe == "stand":
    add(stand(m[-1], u(6.0, 7.0), rng))
    return m
  add(stand(m[-1], 1.0, rng))
  if recipe in ("walk_straight", "trot_straight"):
    v = u(1.0, 1.2) if recipe.startswith("walk") else u(2.0, 2.6)
    add(path(m[-1], [(u(11.0, 13.0) if v < 1.5 else u(22.0, 26.0), 0.0, v)], sk))
  elif recipe in ("walk_circle", "trot_circle"):
    v, radius = (u(0.9, 1.1), u(1.4, 1.8)) if recipe.startswith("walk") else (u(1.9, 2.3), u(2.5, 3.0))
    add(path(m[-1], [(1.0, 0.0, v), (radius * 2 * np.pi * u(1.0, 1.2), turn / radius, v)], sk))
  elif recipe in ("walk_square", "trot_square"):
    walk = recipe.startswith("walk")
    v, side = (u(1.0, 1.2), u(3.0, 3.5)) if walk else (u(2.0, 2.4), u(5.0, 6.0))
    add(path(m[-1], _square(side, 0.5 if walk else 1.0, v, 0.8 * v, turn), sk))
  elif recipe == "sprint_turns":  # three straight runs and two sharp 180 deg turns (paper Fig. 6)
    top, radius = u(4.9, 5.3), u(1.1, 1.4)
    run = (u(18.0, 22.0), 0.0, top)
    turns = [(np.pi * radius, turn / radius, 2.6), (np.pi * radius, -turn / radius, 2.6)]
    add(path(m[-1], [run, turns[0], run, turns[1], run], sk, accel=(3.0, 4.0)))
  elif recipe.startswith("jump_"):
    _add_jumps(recipe, m, rng, sk, turn)
  elif recipe == "sit":
    for _ in range(2):
      pose = SitPose(height=u(0.2, 0.21), pitch=u(0.56, 0.64))
      add(sit(m[-1], sk, down=u(1.6, 2.0), hold=u(2.0, 3.5), up=u(1.4, 1.8), pose=pose))
      add(stand(m[-1], 0.8, rng))
      add(path(m[-1], [(u(1.5, 2.5), 0.0, 1.0)], sk))
  else:
    raise ValueError(f"unknown synthetic recipe {recipe!r}; expected one of {RECIPES}")
  add(stand(m[-1], 1.0, rng))
  return m


def _add_jumps(recipe: str, m: list[Motion], rng: np.random.Generator, sk: DogSkeleton, turn: float) -> None:
  """Appends a jump recipe's blocks to ``m``: six standing jumps (jump_standing), or running jumps with
  run-ups in between: six at a walk-trot (jump_running), five at a trot with a quicker push (jump_long),
  five along a circle (jump_circle). Rises 0.18-0.25 m (robot apex ~0.5-0.6 m)."""
  u = rng.uniform
  if recipe == "jump_standing":  # like the paper's Fig. 7 clip: a jump every ~2.3 s
    for _ in range(6):
      m.append(jump(m[-1], sk, rise=u(0.18, 0.25), crouch=0.12, push=0.3))
      m.append(stand(m[-1], u(1.0, 1.5), rng))
    return
  v, count, run_up, kappa = {
      "jump_running": (u(1.3, 1.6), 6, (2.0, 2.8), 0.0),
      "jump_long": (u(1.8, 2.0), 5, (2.6, 3.2), 0.0),
      "jump_circle": (u(1.3, 1.5), 5, (2.0, 2.6), turn / u(2.6, 3.2)),
  }[recipe]
  push = 0.2 if recipe == "jump_long" else 0.25
  land = 0.3 / v  # landing feet end <= 0.15 m behind their standing place: the gait resumes without a hop
  for _ in range(count):
    m.append(path(m[-1], [(u(*run_up), kappa, v)], sk, end_speed=v))
    m.append(jump(m[-1], sk, rise=u(0.19, 0.23), push=push, land=land))
  m.append(path(m[-1], [(3.0, kappa, v)], sk))


RECIPES: tuple[str, ...] = (
    "stand", "walk_straight", "walk_circle", "walk_square", "trot_straight", "trot_circle",
    "trot_square", "sprint_turns", "jump_running", "jump_standing", "jump_long", "jump_circle", "sit",
)  # fmt: skip


def generate_clip(recipe: str, seed: int = 0, skeleton: DogSkeleton = DogSkeleton()) -> kp_lib.KeypointClip:
  """One synthetic dog clip of ``recipe`` (one of :data:`RECIPES`), deterministic in ``seed``."""
  if recipe not in RECIPES:
    raise ValueError(f"unknown synthetic recipe {recipe!r}; expected one of {RECIPES}")
  rng = np.random.default_rng([seed, RECIPES.index(recipe)])
  motion = concatenate(_build(recipe, rng, skeleton)[1:])
  return make_keypoint_clip(recipe, motion, skeleton, seed)


def generate_library(
    seed: int = 0, recipes: Sequence[str] = RECIPES, skeleton: DogSkeleton = DogSkeleton()
) -> list[kp_lib.KeypointClip]:
  """Synthetic clips of every recipe (about 3.3 minutes of dog motion for the default recipes)."""
  return [generate_clip(r, seed, skeleton) for r in recipes]
