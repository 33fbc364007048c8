"""Offscreen rendering of robot motions and videos, in the look of the paper's Fig. 5.

The simulated robot is drawn dark (the MJCF's own colours), the kinematic reference as a light translucent
"ghost" robot overlaid on it (or standing beside it), on a light floor with a grid, seen by a camera that
follows the robot. Jump obstacles (vqloco.envs.obstacles) are drawn as thin boxes.

Technique: one render-only ``MjModel`` (the scene with a lighter floor, built with ``MjSpec``); for each
frame the sim pose fills the scene by ``mjv_updateScene``, the ghost pose is posed in a second ``MjData``
and its geoms are appended with ``mjv_addGeoms`` and recoloured, obstacles are appended as box geoms.

Rendering needs an OpenGL backend. Without a display, ``import vqloco`` sets ``MUJOCO_GL`` to ``egl`` (or
``osmesa``) software rendering when the user has not set it (vqloco._runtime); :func:`check_rendering`
says whether a context can be made here. Videos: ``.mp4`` (H.264 via imageio-ffmpeg) or ``.gif``.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vqloco import fileio, networks, paths, robots
from vqloco import robot as robot_lib
from vqloco.envs.obstacles import Obstacles
from vqloco.motion.sampling import sample_reference

VIDEO_SUFFIXES = (".mp4", ".gif")
MIN_SIZE, MAX_SIZE = 16, 4096  # frame width and height, pixels
GHOST_LAYOUTS = ("overlay", "beside")
CAMERA_TARGETS = ("robot", "reference", "both")
_GL_HELP = ("install a headless OpenGL backend (apt-get install libegl1 libgl1-mesa-dri, or libosmesa6) and "
            "set MUJOCO_GL=egl or MUJOCO_GL=osmesa before Python starts (see README 'Rendering')")


class RenderingUnavailableError(RuntimeError):
  """No OpenGL context can be made for offscreen rendering."""


@dataclasses.dataclass(frozen=True)
class CameraConfig:
  """A free camera that looks at the (smoothed) tracked root position.

  Attributes:
    distance: camera distance from the look-at point, m.
    azimuth: camera azimuth, degrees (MuJoCo's convention: 90 looks along +y).
    elevation: camera elevation, degrees (negative looks down).
    lookat_height: height of the look-at point, m (fixed, so the camera does not bob with the trunk).
    smoothing: weight of the new root position per frame, in (0, 1]; 1 follows it rigidly.
    track: follow the target; False looks at the first frame's target throughout.
    target: what the camera follows: "robot" (the sim robot), "reference" (the ghost) or "both" (their
      midpoint; the "beside" layout always uses it).
  """

  distance: float = 1.6
  azimuth: float = 135.0
  elevation: float = -18.0
  lookat_height: float = 0.22
  smoothing: float = 0.25
  track: bool = True
  target: str = "robot"

  def __post_init__(self):
    if self.target not in CAMERA_TARGETS:
      raise ValueError(f"CameraConfig.target must be one of {CAMERA_TARGETS}, got {self.target!r}")
    if not self.distance > 0:
      raise ValueError(f"CameraConfig.distance must be > 0 m, got {self.distance}")
    if not 0 < self.smoothing <= 1:
      raise ValueError(f"CameraConfig.smoothing must be in (0, 1], got {self.smoothing}")


@dataclasses.dataclass(frozen=True)
class RenderStyle:
  """Colours and quality.

  Attributes:
    ghost_rgba: colour of every ghost (reference) geom, RGBA in [0, 1].
    obstacle_rgba: colour of the jump obstacles.
    ghost_layout: "overlay" (ghost on the robot) or "beside" (ghost shifted by ``beside_offset``).
    beside_offset: world shift of the ghost in the "beside" layout, m [3].
    shadows: draw shadows (about half the render time in software GL).
    multisamples: MSAA samples (0 = off; each doubles the cost in software GL).
  """

  ghost_rgba: tuple[float, float, float, float] = (0.93, 0.95, 1.0, 0.35)
  obstacle_rgba: tuple[float, float, float, float] = (0.85, 0.35, 0.2, 0.9)
  ghost_layout: str = "overlay"
  beside_offset: tuple[float, float, float] = (0.0, 0.6, 0.0)
  shadows: bool = True
  multisamples: int = 0

  def __post_init__(self):
    if self.ghost_layout not in GHOST_LAYOUTS:
      raise ValueError(f"RenderStyle.ghost_layout must be one of {GHOST_LAYOUTS}, got {self.ghost_layout!r}")
    if self.multisamples < 0:
      raise ValueError(f"RenderStyle.multisamples must be >= 0, got {self.multisamples}")


# ------------------------------------------------------------------------------------------------ model


@functools.lru_cache(maxsize=4)
def make_render_model(
    width: int, height: int, multisamples: int = 0, robot: str = robots.DEFAULT_ROBOT
) -> mujoco.MjModel:
  """A robot's flat-ground scene restyled for videos: light floor with grid lines, light sky, no reflections.

  Args:
    width, height: largest frame size the model's offscreen buffer must hold, pixels.
    multisamples: MSAA samples of the offscreen buffer.
    robot: the registered robot (vqloco.robots) whose scene is drawn.
  """
  spec = mujoco.MjSpec.from_file(str(paths.asset(robots.get_spec(robot).scene)))
  for texture in spec.textures:
    if texture.builtin == mujoco.mjtBuiltin.mjBUILTIN_CHECKER:
      texture.rgb1, texture.rgb2, texture.markrgb = (0.66, 0.67, 0.68), (0.60, 0.61, 0.63), (0.4, 0.42, 0.45)
    elif texture.builtin == mujoco.mjtBuiltin.mjBUILTIN_GRADIENT:
      texture.rgb1, texture.rgb2 = (0.93, 0.95, 0.98), (0.75, 0.8, 0.88)
  for material in spec.materials:
    material.reflectance = 0.0  # a reflection pass costs as much as the scene itself in software GL
  spec.visual.global_.offwidth = max(int(width), spec.visual.global_.offwidth)
  spec.visual.global_.offheight = max(int(height), spec.visual.global_.offheight)
  spec.visual.quality.shadowsize = 1024
  spec.visual.quality.offsamples = int(multisamples)
  return spec.compile()


def _open_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
  """A ``mujoco.Renderer``; raises :class:`RenderingUnavailableError` (with the fix) when GL fails."""
  try:
    return mujoco.Renderer(model, height, width, max_geom=2000)
  except Exception as err:  # noqa: BLE001  (ImportError, RuntimeError, mujoco.FatalError, ...)
    raise RenderingUnavailableError(
        f"offscreen rendering failed (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {err}; {_GL_HELP}"
    ) from err


def check_rendering() -> str | None:
  """None when an offscreen OpenGL context works here, else the reason (with how to fix it)."""
  try:
    with _open_renderer(make_render_model(16, 16), 16, 16) as renderer:
      renderer.render()
  except RenderingUnavailableError as err:
    return str(err)
  except Exception as err:  # noqa: BLE001  (a context that cannot draw)
    return f"offscreen rendering failed: {err}; {_GL_HELP}"
  return None


# ------------------------------------------------------------------------------------------------ frames


def compute_camera_track(root_xy: np.ndarray, smoothing: float) -> np.ndarray:
  """[T, 2] exponentially smoothed look-at points: p_0 = x_0, p_t = p_{t-1} + s (x_t − p_{t-1}).

  Args:
    root_xy: [T, 2] tracked horizontal positions, m.
    smoothing: s in (0, 1].
  """
  root_xy = np.asarray(root_xy, np.float64)
  out = np.empty_like(root_xy)
  point = root_xy[0]
  for t, x in enumerate(root_xy):
    point = point + smoothing * (x - point)
    out[t] = point
  return out


def _check_qpos(name: str, qpos: np.ndarray, nq: int, frames: int | None = None) -> np.ndarray:
  qpos = np.asarray(qpos, np.float64)
  if qpos.ndim != 2 or qpos.shape[1] != nq or qpos.shape[0] < 1:
    raise ValueError(f"{name}: expected qpos of shape [T >= 1, {nq}], got {qpos.shape}")
  if frames is not None and qpos.shape[0] != frames:
    raise ValueError(f"{name}: {qpos.shape[0]} frames, expected {frames} (one per sim frame)")
  if not np.all(np.isfinite(qpos)):
    raise ValueError(f"{name}: non-finite values in frame(s) {np.flatnonzero(~np.isfinite(qpos).all(1))[:5]}")
  return qpos


def _obstacle_frames(obstacles: Obstacles | None, frames: int) -> list[tuple[np.ndarray, ...]]:
  """Per frame: (centres [n, 3], rotations [n, 3, 3], half-sizes [n, 3]) of the valid obstacles."""
  if obstacles is None:
    return [(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)))] * frames
  center, valid = np.asarray(obstacles.center, np.float64), np.asarray(obstacles.valid, bool)
  rot, half = np.asarray(obstacles.rotation, np.float64), np.asarray(obstacles.half_size, np.float64)
  if center.ndim == 2:  # static obstacles: the same for every frame
    center, valid, rot = center[None], valid[None], rot[None]
  half = half.reshape(-1, 3)  # [1, 3] shared or [T, 3] per frame
  if center.shape[0] not in (1, frames) or center.shape[-1] != 3 or half.shape[0] not in (1, frames):
    raise ValueError(f"obstacles: centres {center.shape} / half-sizes {half.shape}, expected [K, 3] or "
                     f"[{frames}, K, 3] / [3] or [{frames}, 3]")
  out = []
  for t in range(frames):
    i = min(t, center.shape[0] - 1)
    h = np.broadcast_to(half[min(t, half.shape[0] - 1)], center[i].shape)
    out.append((center[i][valid[i]], rot[i][valid[i]], h[valid[i]]))
  return out


def _add_geom(scene: mujoco.MjvScene, size, pos, mat, rgba) -> None:
  if scene.ngeom >= scene.maxgeom:
    raise ValueError(f"render scene is full ({scene.maxgeom} geoms)")
  mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_BOX, np.asarray(size),
                      np.asarray(pos), np.asarray(mat).reshape(9), np.asarray(rgba, np.float32))
  scene.ngeom += 1


def _add_ghost(model, ghost: mujoco.MjData, scene: mujoco.MjvScene, rgba) -> None:
  first = scene.ngeom
  mujoco.mjv_addGeoms(model, ghost, mujoco.MjvOption(), mujoco.MjvPerturb(),
                      mujoco.mjtCatBit.mjCAT_DYNAMIC, scene)
  for i in range(first, scene.ngeom):
    scene.geoms[i].rgba[:] = rgba


def render_frames(
    qpos: np.ndarray,
    ghost_qpos: np.ndarray | None = None,
    *,
    obstacles: Obstacles | None = None,
    width: int = 640,
    height: int = 480,
    camera: CameraConfig | None = None,
    style: RenderStyle | None = None,
    robot: str = robots.DEFAULT_ROBOT,
) -> np.ndarray:
  """Renders the robot (a registered name, vqloco.robots) at every pose, with an optional reference ghost and
  obstacles.

  Args:
    qpos: [T, nq] robot generalized positions (root xyz m, root quaternion (w, x, y, z), joints rad).
    ghost_qpos: [T, nq] reference poses drawn as a translucent ghost, or None.
    obstacles: jump obstacles, static ([K] slots) or per frame ([T, K] slots), or None.
    width, height: frame size, pixels.
    camera: the tracking camera (default :class:`CameraConfig`).
    style: colours and quality (default :class:`RenderStyle`).

  Returns:
    uint8 [T, height, width, 3] RGB frames.

  Raises:
    ValueError: bad shapes, non-finite poses or a bad frame size.
    RenderingUnavailableError: no OpenGL backend works here.
  """
  camera, style = camera or CameraConfig(), style or RenderStyle()
  if width < 1 or height < 1:
    raise ValueError(f"frame size must be positive, got {width}x{height}")
  model = make_render_model(width, height, style.multisamples, robot)
  qpos = _check_qpos("qpos", qpos, model.nq)
  ghost = None if ghost_qpos is None else _check_qpos("ghost_qpos", ghost_qpos, model.nq, len(qpos)).copy()
  root = robot_lib.make_robot(model, robot).root_qpos_adr
  tracked = qpos[:, root : root + 2]
  if ghost is not None:
    beside = style.ghost_layout == "beside"
    if beside:
      ghost[:, root : root + 3] += np.asarray(style.beside_offset)
    if beside or camera.target == "both":
      tracked = 0.5 * (tracked + ghost[:, root : root + 2])
    elif camera.target == "reference":
      tracked = ghost[:, root : root + 2]
  tracked = tracked if camera.track else tracked[:1].repeat(len(qpos), 0)
  lookat = compute_camera_track(tracked, camera.smoothing)
  cam = mujoco.MjvCamera()
  cam.distance, cam.azimuth, cam.elevation = camera.distance, camera.azimuth, camera.elevation
  boxes = _obstacle_frames(obstacles, len(qpos))
  data, ghost_data = mujoco.MjData(model), mujoco.MjData(model)
  out = np.empty((len(qpos), height, width, 3), np.uint8)
  with _open_renderer(model, width, height) as renderer:
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = style.shadows
    for t in range(len(qpos)):
      data.qpos[:] = qpos[t]
      mujoco.mj_kinematics(model, data)
      mujoco.mj_camlight(model, data)  # light directions: without them the floor is unlit and unshadowed
      cam.lookat[:] = (*lookat[t], camera.lookat_height)
      renderer.update_scene(data, cam)
      if ghost is not None:
        ghost_data.qpos[:] = ghost[t]
        mujoco.mj_kinematics(model, ghost_data)
        _add_ghost(model, ghost_data, renderer.scene, style.ghost_rgba)
      for c, r, h in zip(*boxes[t]):
        _add_geom(renderer.scene, h, c, r, style.obstacle_rgba)
      renderer.render(out=out[t])
  return out


# ------------------------------------------------------------------------------------------------ videos


def write_video(frames: np.ndarray, path: str | os.PathLike, fps: float = 30.0) -> Path:
  """Writes frames as ``.mp4`` (H.264, yuv420p) or ``.gif`` (by the suffix), atomically.

  H.264 needs even frame sizes: odd widths/heights are padded by one edge pixel.

  Args:
    frames: uint8 [T, H, W, 3] RGB.
    path: output file, ``.mp4`` or ``.gif``.
    fps: frames per second (the control rate is 30).

  Raises:
    ValueError: another suffix, frames that are not uint8 [T >= 1, H, W, 3], or fps <= 0.
  """
  import imageio.v3 as iio  # noqa: PLC0415  (imports the ffmpeg/pillow plugins lazily)

  path = Path(path)
  suffix = path.suffix.lower()
  if suffix not in VIDEO_SUFFIXES:
    raise ValueError(f"{path}: video files must end in one of {VIDEO_SUFFIXES}")
  frames = np.asarray(frames)
  if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) < 1:
    raise ValueError(f"{path}: frames must be uint8 [T >= 1, H, W, 3], got {frames.dtype} {frames.shape}")
  if not fps > 0:
    raise ValueError(f"{path}: fps must be > 0, got {fps}")
  if suffix == ".gif":
    encoded = iio.imwrite("<bytes>", frames, extension=".gif", plugin="pillow", duration=1000.0 / fps, loop=0)
  else:
    pad = ((0, 0), (0, frames.shape[1] % 2), (0, frames.shape[2] % 2), (0, 0))
    with warnings.catch_warnings():  # JAX warns on any fork; ffmpeg is fork + exec, which is safe
      warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
      encoded = iio.imwrite("<bytes>", np.pad(frames, pad, mode="edge"), extension=".mp4", plugin="FFMPEG",
                            fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=1)
  with fileio.atomic_writer(path, "wb") as f:
    f.write(encoded)
  path.chmod(0o644)  # a video is for sharing: the usual file mode, not the temp file's 0600
  return path


def read_video(path: str | os.PathLike) -> np.ndarray:
  """uint8 [T, H, W, 3] frames of an ``.mp4`` or ``.gif`` (for checks and notebooks)."""
  import imageio.v3 as iio  # noqa: PLC0415

  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"video not found: {path}")
  plugin = "FFMPEG" if path.suffix.lower() == ".mp4" else None
  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
    return np.asarray(iio.imread(path, index=None, plugin=plugin))[..., :3]


def render_qpos_sequence(
    qpos: np.ndarray,
    out: str | os.PathLike,
    *,
    ghost_qpos: np.ndarray | None = None,
    obstacles: Obstacles | None = None,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    camera: CameraConfig | None = None,
    style: RenderStyle | None = None,
    robot: str = robots.DEFAULT_ROBOT,
) -> Path:
  """Renders a pose sequence (e.g. a stage-2 stick rollout) of ``robot`` straight to a video file.

  Args:
    qpos: [T, nq] robot poses; ghost_qpos: [T, nq] optional reference ghost (see :func:`render_frames`).
    out: ``.mp4`` or ``.gif`` path.
    obstacles, width, height, camera, style: as :func:`render_frames`.
    fps: frames per second of the poses.

  Returns:
    The written path.
  """
  frames = render_frames(qpos, ghost_qpos, obstacles=obstacles, width=width, height=height, camera=camera,
                         style=style, robot=robot)
  return write_video(frames, out, fps)


# ------------------------------------------------------------------------------------- stage-1 rollouts


class ImitationRollout(NamedTuple):
  """A deterministic stage-1 episode from a clip's first frame (frames end at the episode's end).

  Attributes:
    qpos: [T, nq] simulated poses, one per control step.
    ref_qpos: [T, nq] reference poses at the same clip times.
    obstacles: the jump obstacles at every frame ([T, K] slots).
    codes: [T] int codebook index the policy chose at each frame.
    ended: why the frames end: "clip_end" or "time_limit" (truncation), "termination" (early
      termination), "non_finite" (physics diverged), or "seconds" (the requested length).
  """

  qpos: np.ndarray
  ref_qpos: np.ndarray
  obstacles: Obstacles
  codes: np.ndarray
  ended: str


def _make_rollout_fn(env: Any, nets: Any, num_steps: int):
  """Jitted ``(params, normalizer, clip_id, key) -> (qpos, ref qpos, obstacles, done, truncated, codes)``."""
  from vqloco.training import evaluate  # noqa: PLC0415  (training is heavy; only stage-1 videos need it)

  def run(params, normalizer, clip_id, key):
    def step(state, _):
      out = nets.apply(params, normalizer, networks.make_observation(state.obs, nets.observation_sizes[0]))
      ref = env.reference_data(sample_reference(env.library, state.clip_id, state.clip_time))
      nxt = env.step(state, out.mean)
      record = (state.pipeline_state.qpos, ref.qpos, state.obstacles, nxt.done > 0, nxt.truncation > 0,
                out.quantized.index)
      return nxt, record

    state = evaluate.reset_to(env, key, clip_id, jnp.zeros(()))
    return jax.lax.scan(step, state, None, length=num_steps)[1]

  return jax.jit(run)


def rollout_imitation(policy: Any, env: Any, clip_id: int, num_steps: int, seed: int = 0) -> ImitationRollout:
  """Runs ``policy`` (vqloco.load_policy) deterministically on ``env`` from clip ``clip_id`` at t = 0.

  Frame t is the state before step t; frames stop after the step whose episode ends (the env auto-resets
  there) or before the first non-finite pose.
  """
  fn = _make_rollout_fn(env, policy.nets, num_steps)
  qpos, ref, obstacles, done, truncated, codes = jax.device_get(
      fn(policy.params, policy.normalizer, np.int32(clip_id), jax.random.PRNGKey(seed)))
  finite = np.isfinite(qpos).all(axis=1)
  n, ended = num_steps, "seconds"
  if np.any(done):
    n = int(np.argmax(done)) + 1
    ended = "termination" if not truncated[n - 1] else (
        "clip_end" if n < env.config.max_episode_steps else "time_limit")
  if not finite[:n].all():
    n, ended = int(np.argmin(finite)), "non_finite"
  return ImitationRollout(qpos=qpos[:n], ref_qpos=ref[:n], obstacles=jax.tree.map(lambda x: x[:n], obstacles),
                          codes=codes[:n], ended=ended)


def make_render_env(policy: Any, run_dir: str | os.PathLike, early_termination: bool = False) -> Any:
  """The evaluation env of a run (vqloco.training.evaluate.make_eval_env, randomization off).

  With ``early_termination`` off, falls do not end the episode, so a video shows what the policy does
  for the whole clip; only the clip's end (or non-finite physics) stops it.
  """
  from vqloco.training import evaluate, imitation  # noqa: PLC0415

  config = policy.run.env
  config = dataclasses.replace(
      config, termination=dataclasses.replace(config.termination, early_termination=early_termination))
  physics = imitation.make_physics(config)
  library = imitation.make_library(imitation.read_run_clips(run_dir), physics.robot)
  return evaluate.make_eval_env(library, config, randomization=False, physics=physics)


def render_imitation(
    run_dir: str | os.PathLike,
    clip: str,
    out: str | os.PathLike,
    seconds: float = 3.0,
    *,
    gif: bool = False,
    early_termination: bool = False,
    width: int = 640,
    height: int = 480,
    camera: CameraConfig | None = None,
    style: RenderStyle | None = None,
    step: int | None = None,
) -> dict[str, Any]:
  """Rolls a stage-1 policy on one of its clips and renders the sim robot against the reference ghost.

  Args:
    run_dir: a stage-1 run directory (vqloco.training.imitation.train_imitation).
    clip: name of one of the run's clips.
    out: ``.mp4`` or ``.gif`` to write.
    seconds: video length, s (at most the clip's length; looping clips: the evaluation's 20 s).
    gif: also write a GIF beside an ``.mp4`` (same name, ``.gif``).
    early_termination: stop at the env's early termination (default: show falls too).
    width, height, camera, style: as :func:`render_frames`.
    step: checkpoint step (default: the latest).

  Returns:
    ``{"paths", "clip", "frames", "seconds", "ended", "checkpoint_step", "joint_rmse_rad",
    "root_pos_error_m"}`` (errors of the sim against the reference over the rendered frames).

  Raises:
    FileNotFoundError: no run directory / checkpoint. ValueError: unknown clip, bad seconds or output.
  """
  from vqloco.training import evaluate, policy_io  # noqa: PLC0415

  from vqloco.training import imitation  # noqa: PLC0415
  from vqloco.validate import outputs, run_dirs  # noqa: PLC0415

  out = outputs.check_output_file(out, "video", VIDEO_SUFFIXES)
  if gif and out.suffix.lower() != ".gif":
    outputs.check_output_file(out.with_suffix(".gif"), "GIF", (".gif",))
  if not (np.isfinite(seconds) and seconds > 0):
    raise ValueError(f"seconds must be > 0 (and finite), got {seconds}")
  for name, size in (("width", width), ("height", height)):
    if isinstance(size, bool) or not isinstance(size, int) or not MIN_SIZE <= size <= MAX_SIZE:
      raise ValueError(f"{name} must be an int in [{MIN_SIZE}, {MAX_SIZE}] pixels, got {size!r}")
  run_dirs.check_trained_run(run_dir, run_dirs.STAGE1)
  names = [c.name for c in imitation.read_run_clips(run_dir)]
  if clip not in names:
    raise ValueError(f"run {run_dir} has no clip {clip!r}; its clips are {names}")
  policy = policy_io.load_policy(run_dir, step)
  env = make_render_env(policy, run_dir, early_termination)
  clip_id = env.library.clip_index(clip)
  horizon = int(evaluate.clip_steps(env.library, env.dt)[clip_id])
  roll = rollout_imitation(policy, env, clip_id, max(1, min(int(round(seconds / env.dt)), horizon)))
  if len(roll.qpos) == 0:
    raise ValueError(f"clip {clip!r}: the physics diverged at the first step; nothing to render")
  frames = render_frames(roll.qpos, roll.ref_qpos, obstacles=roll.obstacles, width=width, height=height,
                         camera=camera, style=style, robot=env.config.robot)
  written = [write_video(frames, out, 1.0 / env.dt)]
  if gif and out.suffix.lower() != ".gif":
    written.append(write_video(frames, out.with_suffix(".gif"), 1.0 / env.dt))
  j, r = env.physics.robot.joint_qpos_adr, env.physics.robot.root_qpos_adr
  root_error = np.linalg.norm(roll.qpos[:, r : r + 3] - roll.ref_qpos[:, r : r + 3], axis=-1)
  return {
      "paths": [str(p) for p in written], "clip": clip, "frames": len(frames),
      "seconds": len(frames) * env.dt, "ended": roll.ended, "checkpoint_step": policy.step,
      "joint_rmse_rad": float(np.sqrt(np.mean((roll.qpos[:, j] - roll.ref_qpos[:, j]) ** 2))),
      "root_pos_error_m": float(np.mean(root_error)),
  }
