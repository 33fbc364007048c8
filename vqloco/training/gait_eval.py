"""Evaluation of a stage-2 (gait activation) policy: the paper's Fig. 9 and gait-switching measurements.

All runs use the deterministic policy (most likely code) and external targets
(vqloco.envs.GaitActivationEnv.set_targets every control step), batched as ONE vmapped rollout per setting.
The headline setting is the evaluation protocol's domain randomization (vqloco.training.evaluate's
:func:`~vqloco.training.evaluate.protocol_randomization`: the paper's floor friction U(0.9, 2.0) drawn uniformly,
the robot's torque-limit range, pushes; ``episodes`` draws per command, the results averaged over them) whatever
randomization the run trained with, so that an arm that changes ``env.randomization.*`` is ranked on the same
draws as its control; the nominal setting (randomization off, the MJCF floor, one episode) is reported beside it
under ``"nominal"``. Both score the paper's context reward
(:data:`PROTOCOL_REWARD`), whatever reward coefficients or velocity error the run trained with. Per setting:

* ``grid``: target speed 0.5..3.0 m/s (step 0.5) x direction 0..337.5 deg (step 22.5), height 0.3 m, the
  robot starting at rest facing the target direction; ``reward`` is the velocity tracking reward
  exp(cos(θ − θᵈ) − 1) · exp(−|v − vᵈ|) (the context reward without its height factor) averaged over the
  horizon, steps after a fall counting 0; ``mean_velocity_tracking_reward`` is its mean over the grid and
  ``mean_velocity_tracking_reward_le_1_5`` over the cells up to 1.5 m/s;
* ``mean_context_reward``: the full r_c averaged the same way over the grid;
* ``height``: per target height (0.1, 0.3, 0.5 m) at ``height_speed`` m/s (sits at ``sit_speed``, 0) in four
  directions, the mean root height after the first ``settle_s`` s (alive steps only; None when all four
  fell before); ``height_apex``: the highest root height after ``settle_s`` (alive steps), mean over the four
  runs that lived past it: a jump's apex, which its mean height (crouch, flight, landing) hides;
  ``height_separated``: sit mean < walk/run mean and jump apex > walk/run apex (the issue's sit < walk < jump
  apex; None when a target fell);
* ``switch``: a target change at ``switch_s`` (walk→run, run→walk, stand→sit, walk→jump); the switch time is
  the first time after the change when the measured speed or height is nearer the new target than the value
  held in the 0.5 s before the change (None when it never is);
* ``stick``: the scripted ``square`` stick path (vqloco.commands.stick) followed from rest:
  :func:`stick_tracking_metrics` (speed error, heading error, longest stall, fall).

:func:`evaluate_gait` writes the JSON, ``grid.csv`` and the polar heat map ``fig9_velocity_tracking.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import fileio
from vqloco.commands import stick as stick_lib
from vqloco.envs import gait_activation as gait_env
from vqloco.motion import gaits
from vqloco.networks import context as context_lib
from vqloco.rewards import context as context_reward
from vqloco.training import evaluate, host_loop
from vqloco.training import gait as gait_lib
from vqloco.validate import outputs, run_dirs

GRID_SPEEDS: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
SLOW_SPEED = 1.5  # m/s: ``mean_velocity_tracking_reward_le_1_5`` averages the grid cells up to this speed
DEFAULT_EPISODES = 4  # randomized episodes per command (the evaluation protocol's, vqloco.training.evaluate)
# The stick metrics: a commanded speed at or above STICK_MOVING_SPEED asks the robot to move; a moving step
# whose achieved speed is below STALL_FRACTION of the commanded one is stalled.
STICK_MOVING_SPEED = 0.2  # m/s
STALL_FRACTION = 0.25
GRID_DIRECTIONS_DEG: tuple[float, ...] = tuple(22.5 * i for i in range(16))
WALK_HEIGHT = gaits.WALK_HEIGHT
# name: (speed before, height before, speed after, height after, measured quantity)
SWITCHES: dict[str, tuple[float, float, float, float, str]] = {
    "walk_to_run": (1.0, gaits.WALK_HEIGHT, 2.5, gaits.WALK_HEIGHT, "speed"),
    "run_to_walk": (2.5, gaits.WALK_HEIGHT, 1.0, gaits.WALK_HEIGHT, "speed"),
    "stand_to_sit": (0.0, gaits.WALK_HEIGHT, 0.0, gaits.SIT_HEIGHT, "height"),
    "walk_to_jump": (1.0, gaits.WALK_HEIGHT, 1.0, gaits.JUMP_HEIGHT, "height"),
}


class StepRecord(NamedTuple):
  """Per control step of a command rollout, [T, B] each (``code_index`` int32, ``alive`` bool)."""

  velocity: jnp.ndarray  # [T, B, 2] root horizontal velocity, world frame, m/s
  position: jnp.ndarray  # [T, B, 2] root horizontal position, world frame, m
  height: jnp.ndarray  # root height, m
  tracking: jnp.ndarray  # direction factor x speed factor
  context_reward: jnp.ndarray  # r_c
  code_index: jnp.ndarray
  alive: jnp.ndarray  # no fall yet (this step and all before)


# Every stage-2 evaluation scores the paper's context reward (coefficients 1, the speed error), whatever reward
# the run trained with, so arms that change env.reward.* are ranked on the same figure (before 2026-12-25 the
# evaluation used the run's own reward: E27's "vector" arm was scored with its own vector error).
PROTOCOL_REWARD = context_reward.ContextRewardConfig()


def eval_env_config(
    config: gait_env.GaitActivationEnvConfig, num_steps: int, randomization: bool = False
) -> gait_env.GaitActivationEnvConfig:
  """A run's gait env config for evaluation: the protocol's domain randomization
  (:func:`vqloco.training.evaluate.protocol_randomization`, whatever the run trained with; ``randomization``)
  or none, the :data:`PROTOCOL_REWARD`, and no time limit within ``num_steps`` control steps."""
  config = (dataclasses.replace(config, randomization=evaluate.protocol_randomization(config.robot))
            if randomization else gait_env.eval_gait_config(config))
  steps = max(config.max_episode_steps, num_steps + 1)
  return dataclasses.replace(config, max_episode_steps=steps, reward=PROTOCOL_REWARD)


def make_eval_env(
    policy: gait_lib.LoadedGaitPolicy, num_steps: int, randomization: bool = False
) -> gait_env.GaitActivationEnv:
  """The run's gait env for evaluation (:func:`eval_env_config`)."""
  return gait_env.GaitActivationEnv(eval_env_config(policy.run.env, num_steps, randomization))


def make_command_rollout(
    policy: gait_lib.LoadedGaitPolicy, env: gait_env.GaitActivationEnv, num_steps: int
) -> Callable[[jnp.ndarray, jnp.ndarray, jax.Array], StepRecord]:
  """Jitted ``(commands [T, B, 3], headings [B] rad, key) -> StepRecord``: B envs start at rest facing
  ``headings`` and follow the per-step commands (direction rad, speed m/s, height m)."""
  jitted = command_rollout_fn(policy.nets, env, num_steps)
  return lambda commands, headings, key: jitted(policy.params, policy.normalizer, policy.frozen,
                                                jnp.asarray(commands, jnp.float32),
                                                jnp.asarray(headings, jnp.float32), key)


def command_rollout_fn(
    nets: context_lib.ContextPolicyNetworks, env: gait_env.GaitActivationEnv, num_steps: int
) -> Callable[..., StepRecord]:
  """:func:`make_command_rollout` with the policy's parts as arguments: jitted ``(params, normalizer, frozen,
  commands [T, B, 3], headings [B], key) -> StepRecord``, so one compiled rollout serves every checkpoint of a
  run (the periodic evaluation)."""
  robot = env.physics.robot
  r, v = robot.root_qpos_adr, robot.root_qvel_adr

  def run(params, normalizer, frozen, commands, headings, key):
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(headings.shape[0]))
    state = jax.vmap(env.reset_external)(keys, commands[0], headings)

    def step(carry, command):
      state, alive = carry
      state = jax.vmap(env.set_targets)(state, command)
      obs = context_lib.make_gait_observation(state.obs)
      sample = context_lib.sample_codes(nets, params, normalizer, frozen, obs, key, deterministic=True)
      nxt = jax.vmap(env.step)(state, sample.action)
      alive = alive & ~((nxt.done > 0) & ~(nxt.truncation > 0))
      qpos, qvel = nxt.pipeline_state.qpos, nxt.pipeline_state.qvel
      m = nxt.metrics
      record = StepRecord(
          velocity=qvel[:, v : v + 2], position=qpos[:, r : r + 2], height=qpos[:, r + 2],
          tracking=m["context/direction_factor"] * m["context/speed_factor"],
          context_reward=m["reward/reward_context"], code_index=sample.index, alive=alive,
      )
      return (nxt, alive), record

    _, records = jax.lax.scan(step, (state, jnp.ones(headings.shape, bool)), commands[:num_steps])
    return records

  return jax.jit(run)


@dataclasses.dataclass(frozen=True)
class GaitEvalConfig:
  """Grid and horizon of :func:`evaluate_gait` (defaults: the paper's Fig. 9 grid).

  Attributes:
    speeds: grid target speeds, m/s.
    directions_deg: grid target directions, deg (world frame; the robot starts facing them).
    seconds: horizon of every run, s.
    heights: target heights of the height test, m.
    height_speed: speed of the height test's walk/run and jump targets, m/s.
    sit_speed: speed of its sit targets (below the gait env's sit height threshold), m/s: a dog sits still,
      and at 1 m/s walking on scores more context reward than sitting.
    settle_s: the height test ignores the first this many seconds.
    switch_s: time of the target change of the switch tests, s (< seconds).
    seed: PRNG seed (resets).
    episodes: randomized episodes per command (domain draws), averaged; the nominal setting runs one.
    stick_path: the scripted stick path (vqloco.commands.stick.SCRIPTED_PATHS) run inside the evaluation
      (None: none).
  """

  speeds: tuple[float, ...] = GRID_SPEEDS
  directions_deg: tuple[float, ...] = GRID_DIRECTIONS_DEG
  seconds: float = 5.0
  heights: tuple[float, ...] = gaits.TARGET_HEIGHTS
  height_speed: float = 1.0
  sit_speed: float = 0.0
  settle_s: float = 1.0
  switch_s: float = 2.5
  seed: int = 0
  episodes: int = DEFAULT_EPISODES
  stick_path: str | None = "square"

  def __post_init__(self):
    if not self.speeds or not self.directions_deg or not self.heights:
      raise ValueError("GaitEvalConfig: speeds, directions_deg and heights must be non-empty")
    if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or not 1 <= self.episodes <= 64:
      raise ValueError(f"GaitEvalConfig.episodes must be an int in [1, 64], got {self.episodes!r}")
    if self.stick_path is not None and self.stick_path not in stick_lib.SCRIPTED_PATHS:
      raise ValueError(f"GaitEvalConfig.stick_path must be one of {stick_lib.SCRIPTED_PATHS} or None, got "
                       f"{self.stick_path!r}")
    if not 0 < self.switch_s < self.seconds or not 0 <= self.settle_s < self.seconds:
      raise ValueError(f"GaitEvalConfig needs 0 < switch_s < seconds and 0 <= settle_s < seconds, got "
                       f"{self.switch_s}, {self.settle_s}, {self.seconds}")


def build_commands(config: GaitEvalConfig, dt: float) -> tuple[np.ndarray, np.ndarray, dict[str, slice]]:
  """(commands [T, B, 3], headings [B] rad, {"grid", "height", "switch": column slices}) of one rollout."""
  steps = int(round(config.seconds / dt))
  cells = [(math.radians(d), s, WALK_HEIGHT) for s in config.speeds for d in config.directions_deg]
  sit_below = gait_env.GaitTerminationConfig().sit_height_threshold
  heights = [(math.radians(d), config.sit_speed if h < sit_below else config.height_speed, h)
             for h in config.heights for d in (0, 90, 180, 270)]
  before = [(0.0, sp, h) for sp, h, _, _, _ in SWITCHES.values()]
  after = [(0.0, sp, h) for _, _, sp, h, _ in SWITCHES.values()]
  constant = np.asarray(cells + heights + before, np.float32)
  commands = np.repeat(constant[None], steps, axis=0)
  commands[int(round(config.switch_s / dt)):, len(cells) + len(heights):] = np.asarray(after, np.float32)
  n1, n2 = len(cells), len(cells) + len(heights)
  return commands, constant[:, 0].copy(), {"grid": slice(0, n1), "height": slice(n1, n2),
                                           "switch": slice(n2, n2 + len(SWITCHES))}


def switch_time(values: np.ndarray, old_target: float, new_target: float, start: int, dt: float) -> float | None:
  """Seconds after step ``start`` until ``values`` [T] is first nearer ``new_target`` than the mean of the
  0.5 s before ``start`` (the value held under the old target); None if never. ``old_target`` is the
  fallback when there is no history."""
  window = max(1, int(round(0.5 / dt)))
  held = float(np.mean(values[max(0, start - window) : start])) if start > 0 else old_target
  after = values[start:]
  hits = np.nonzero(np.abs(after - new_target) < np.abs(after - held))[0]
  return None if len(hits) == 0 else float((hits[0] + 1) * dt)


def summarize(records: StepRecord, config: GaitEvalConfig, columns: dict[str, slice], dt: float) -> dict[str, Any]:
  """The result dict (module docstring) of a rollout's host records."""
  rec = jax.tree.map(np.asarray, records)
  alive = rec.alive.astype(np.float64)
  grid = columns["grid"]
  tracking = np.mean(alive[:, grid] * rec.tracking[:, grid], axis=0)
  rows, i = [], 0
  for s in config.speeds:
    for d in config.directions_deg:
      rows.append({"speed": float(s), "direction_deg": float(d), "reward": float(tracking[i])})
      i += 1
  settle = int(round(config.settle_s / dt))
  h_cols = np.arange(columns["height"].start, columns["height"].stop).reshape(len(config.heights), 4)
  height, apex = {}, {}
  for target, cols in zip(config.heights, h_cols):
    w = alive[settle:, cols]
    total = float(np.sum(w))  # None when every run fell before settling
    height[f"{target:.1f}"] = float(np.sum(w * rec.height[settle:, cols]) / total) if total > 0 else None
    lived = np.any(w > 0, axis=0)
    peaks = np.max(np.where(w > 0, rec.height[settle:, cols], -np.inf), axis=0)[lived]
    apex[f"{target:.1f}"] = float(np.mean(peaks)) if peaks.size else None
  start = int(round(config.switch_s / dt))
  switch = {}
  for j, (name, (sp0, h0, sp1, h1, what)) in enumerate(SWITCHES.items()):
    col = columns["switch"].start + j
    values = np.linalg.norm(rec.velocity[:, col], axis=-1) if what == "speed" else rec.height[:, col]
    old, new = (sp0, sp1) if what == "speed" else (h0, h1)
    fell = not bool(rec.alive[-1, col])
    switch[name] = {"seconds": None if fell else switch_time(values, old, new, start, dt), "measured": what,
                    "fell": fell}
  slow = [r["reward"] for r in rows if r["speed"] <= SLOW_SPEED + 1e-9]
  return {"grid": rows, "mean_velocity_tracking_reward": float(np.mean(tracking)),
          "mean_velocity_tracking_reward_le_1_5": float(np.mean(slow)) if slow else None,
          "mean_context_reward": float(np.mean(alive[:, grid] * rec.context_reward[:, grid])),
          "fall_fraction": float(1.0 - np.mean(rec.alive[-1, grid])), "height": height, "height_apex": apex,
          "height_separated": height_separation(height, apex), "switch": switch,
          "switch_times": {k: v["seconds"] for k, v in switch.items()}}


def height_class_keys(height: Mapping[str, Any]) -> tuple[str, str, str]:
  """The (sit, walk/run, jump) keys of a target-height map: its lowest, middle and highest target."""
  keys = sorted(height, key=float)
  return keys[0], keys[len(keys) // 2], keys[-1]


def height_separation(height: Mapping[str, float | None], apex: Mapping[str, float | None]) -> bool | None:
  """sit mean < walk/run mean and jump apex > walk/run apex, keyed by the lowest / middle / highest target
  (None when one of them has no value, e.g. every run of a target fell)."""
  if len(height) < 3:
    return None
  sit, walk, jump = height_class_keys(height)
  values = (height[sit], height[walk], apex[walk], apex[jump])
  if any(v is None for v in values):
    return None
  return bool(values[0] < values[1] and values[3] > values[2])


def _mean_or_none(values: Sequence[float | None]) -> float | None:
  known = [v for v in values if v is not None]
  return float(np.mean(known)) if known else None


def average_episodes(results: Sequence[dict[str, Any]]) -> dict[str, Any]:
  """One :func:`summarize` result from several episodes' (same commands, other domain draws): rewards,
  heights, apexes and switch times averaged (None values left out; None when all are), falls as the
  fraction of episodes; ``height_separated`` recomputed from the means; ``switch[name]["measured_episodes"]``
  counts the episodes whose switch time was measured."""
  first = results[0]
  grid = [{**row, "reward": float(np.mean([r["grid"][i]["reward"] for r in results]))}
          for i, row in enumerate(first["grid"])]
  height = {k: _mean_or_none([r["height"][k] for r in results]) for k in first["height"]}
  apex = {k: _mean_or_none([r["height_apex"][k] for r in results]) for k in first["height_apex"]}
  switch = {}
  for name, entry in first["switch"].items():
    seconds = [r["switch"][name]["seconds"] for r in results]
    switch[name] = {"seconds": _mean_or_none(seconds), "measured": entry["measured"],
                    "fell": float(np.mean([bool(r["switch"][name]["fell"]) for r in results])),
                    "measured_episodes": sum(v is not None for v in seconds)}
  out = {"grid": grid, "height": height, "height_apex": apex, "height_separated": height_separation(height, apex),
         "switch": switch, "switch_times": {k: v["seconds"] for k, v in switch.items()}}
  for key in ("mean_velocity_tracking_reward", "mean_velocity_tracking_reward_le_1_5", "mean_context_reward",
              "fall_fraction"):
    out[key] = _mean_or_none([r[key] for r in results])
  return out


def stick_tracking_metrics(
    cmd_direction: np.ndarray, cmd_speed: np.ndarray, velocity: np.ndarray, alive: np.ndarray, dt: float
) -> dict[str, Any]:
  """How a rollout followed a stick command (one env).

  Args:
    cmd_direction, cmd_speed: [T] commanded direction rad and speed m/s.
    velocity: [T, 2] achieved root horizontal velocity, world frame, m/s.
    alive: [T] bool, no fall yet.
    dt: control step, s.

  Returns:
    ``{"speed_error_m_s"``: mean |achieved − commanded speed| over the alive steps,
    ``"heading_error_deg"``: mean |achieved velocity direction − commanded direction| (wrapped to ±180°)
    over the alive steps asked to move (commanded speed >= :data:`STICK_MOVING_SPEED`),
    ``"stalled_s"``: the longest run of alive steps asked to move whose speed stays below
    :data:`STALL_FRACTION` of the commanded one, ``"fell": bool}`` (errors None when no step counts).
  """
  alive = np.asarray(alive, bool)
  speed = np.linalg.norm(velocity, axis=-1)
  moving = alive & (cmd_speed >= STICK_MOVING_SPEED)
  achieved = np.arctan2(velocity[:, 1], velocity[:, 0])
  heading = np.degrees(np.abs(np.angle(np.exp(1j * (achieved - cmd_direction)))))
  stalled = moving & (speed < STALL_FRACTION * cmd_speed)
  longest = run = 0
  for flag in stalled:
    run = run + 1 if flag else 0
    longest = max(longest, run)
  return {"speed_error_m_s": float(np.mean(np.abs(speed - cmd_speed)[alive])) if alive.any() else None,
          "heading_error_deg": float(np.mean(heading[moving])) if moving.any() else None,
          "stalled_s": float(longest * dt), "fell": bool(not alive[-1])}


def _stick_block(records: StepRecord, command: np.ndarray, dt: float) -> dict[str, Any]:
  """:func:`stick_tracking_metrics` of every episode column of a stick rollout, averaged (stall: the
  longest, fell: any)."""
  rec = jax.tree.map(np.asarray, records)
  rows = [stick_tracking_metrics(command[:, 0], command[:, 1], rec.velocity[:, e], rec.alive[:, e], dt)
          for e in range(rec.alive.shape[1])]
  return {"speed_error_m_s": _mean_or_none([r["speed_error_m_s"] for r in rows]),
          "heading_error_deg": _mean_or_none([r["heading_error_deg"] for r in rows]),
          "stalled_s": max(r["stalled_s"] for r in rows), "fell": any(r["fell"] for r in rows),
          "episodes": len(rows)}


def _polar_values(rows: Sequence[dict[str, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
  """(theta edges [D+1] rad, radius edges [S+1] m/s, values [S, D]) of a Fig. 9 grid."""
  speeds = sorted({r["speed"] for r in rows})
  dirs = sorted({r["direction_deg"] for r in rows})
  values = np.full((len(speeds), len(dirs)), np.nan)
  for r in rows:
    values[speeds.index(r["speed"]), dirs.index(r["direction_deg"])] = r["reward"]
  d_step = dirs[1] - dirs[0] if len(dirs) > 1 else 360.0
  s_step = speeds[1] - speeds[0] if len(speeds) > 1 else 0.5
  theta = np.radians(np.append(np.asarray(dirs) - d_step / 2, dirs[-1] + d_step / 2))
  radius = np.append(np.asarray(speeds) - s_step / 2, speeds[-1] + s_step / 2)
  return theta, radius, values


def plot_polar_grids(grids: Mapping[str, Sequence[dict[str, float]]], path: str | Path,
                     title: str = "velocity tracking") -> Path:
  """Fig. 9 polar heat maps side by side (one panel per ``{label: grid rows}``, e.g. the Δq̇ and Δq
  policies; angle = target direction, radius = target speed, one shared 0-1 colour scale) as PNG."""
  import matplotlib  # noqa: PLC0415

  matplotlib.use("Agg")
  import matplotlib.pyplot as plt  # noqa: PLC0415

  if not grids:
    raise ValueError("plot_polar_grids needs at least one grid")
  fig = plt.figure(figsize=(5.6 * len(grids) + 0.8, 5))
  for i, (label, rows) in enumerate(grids.items()):
    ax = fig.add_subplot(1, len(grids), i + 1, projection="polar")
    theta, radius, values = _polar_values(rows)
    mesh = ax.pcolormesh(theta, radius, values, vmin=0.0, vmax=1.0, cmap="viridis", shading="flat")
    ax.set_title(label if len(grids) > 1 else f"{title} (radius: target speed m/s)")
  fig.subplots_adjust(wspace=0.45)
  fig.colorbar(mesh, ax=fig.axes, shrink=0.8, label="reward")
  if len(grids) > 1:
    fig.suptitle(f"{title} (radius: target speed m/s)")
  path = Path(path)
  path.parent.mkdir(parents=True, exist_ok=True)
  fig.savefig(path, dpi=120, bbox_inches="tight")
  plt.close(fig)
  return path


def plot_polar_grid(rows: Sequence[dict[str, float]], path: str | Path, title: str = "velocity tracking") -> Path:
  """The Fig. 9 polar heat map (pcolormesh on a polar axis: angle = direction, radius = speed) as PNG."""
  return plot_polar_grids({title: rows}, path, title)


def mean_by_speed(rows: Sequence[dict[str, float]]) -> dict[float, float]:
  """{target speed m/s: mean reward over the directions} of a Fig. 9 grid."""
  speeds = sorted({r["speed"] for r in rows})
  return {s: float(np.mean([r["reward"] for r in rows if r["speed"] == s])) for s in speeds}


def read_eval_grid(path: str | Path) -> list[dict[str, float]]:
  """The ``grid`` rows of an ``evaluate-gait`` JSON.

  Raises:
    FileNotFoundError: no such file.
    ValueError: not JSON, or no ``grid`` list of ``{speed, direction_deg, reward}`` (the message names the file).
  """
  path = Path(path)
  if not path.is_file():
    raise FileNotFoundError(f"evaluate-gait JSON not found: {path}")
  try:
    grid = json.loads(path.read_text()).get("grid")
  except (json.JSONDecodeError, AttributeError) as err:
    raise ValueError(f"{path}: not an evaluate-gait JSON object ({err})") from err
  keys = ("speed", "direction_deg", "reward")
  if not isinstance(grid, list) or not grid or not all(isinstance(r, dict) and all(k in r for k in keys)
                                                       for r in grid):
    raise ValueError(f"{path}: field 'grid' must be a non-empty list of {{speed, direction_deg, reward}} objects")
  return [{k: float(r[k]) for k in keys} for r in grid]


def write_grid_csv(rows: Sequence[dict[str, float]], path: str | Path) -> None:
  with fileio.atomic_writer(path, "w") as f:
    writer = csv.writer(f)
    writer.writerow(["speed", "direction_deg", "reward"])
    writer.writerows([[r["speed"], r["direction_deg"], f"{r['reward']:.6f}"] for r in rows])


def evaluate_setting(
    policy: gait_lib.LoadedGaitPolicy, config: GaitEvalConfig, randomization: bool,
    compiled: dict | None = None,
) -> dict[str, Any]:
  """The result block (module docstring) of one setting: the protocol's ``randomization`` over
  ``config.episodes`` domain draws per command (averaged, :func:`average_episodes`), or off (one episode);
  with ``"stick"`` when ``config.stick_path`` is set and ``"num_envs"`` (the grid rollout's batch).
  ``compiled``: a dict kept between calls on policies of the same run (networks and env), holding the
  compiled rollouts, so a periodic evaluation compiles them once."""
  compiled = {} if compiled is None else compiled
  commands, headings, columns = build_commands(config, policy.run.env.pd.control_dt)
  episodes, width = (config.episodes if randomization else 1), commands.shape[1]

  def rollout(kind: str, num_steps: int) -> Callable[..., StepRecord]:
    key = (kind, num_steps, randomization)
    if key not in compiled:
      compiled[key] = command_rollout_fn(policy.nets, make_eval_env(policy, num_steps, randomization), num_steps)
    fn = compiled[key]
    return lambda c, h, k: fn(policy.params, policy.normalizer, policy.frozen, jnp.asarray(c, jnp.float32),
                              jnp.asarray(h, jnp.float32), k)

  key = jax.random.PRNGKey(config.seed)
  dt = policy.run.env.pd.control_dt
  records = jax.device_get(rollout("grid", commands.shape[0])(np.tile(commands, (1, episodes, 1)),
                                                              np.tile(headings, episodes), key))
  per_episode = [summarize(jax.tree.map(lambda x, e=e: np.asarray(x)[:, e * width:(e + 1) * width], records),
                           config, columns, dt) for e in range(episodes)]
  result = per_episode[0] if episodes == 1 else average_episodes(per_episode)
  if config.stick_path is not None:
    stick = stick_lib.load_stick_commands(config.stick_path, stick_lib.StickConfig(control_dt=dt)).as_array()
    stick_records = jax.device_get(rollout("stick", len(stick))(np.repeat(stick[:, None], episodes, axis=1),
                                                                np.full(episodes, stick[0, 0]), key))
    result["stick"] = {config.stick_path: _stick_block(stick_records, stick, dt)}
  result["num_envs"] = int(width * episodes)
  return result


PERIODIC_DIRECTIONS_DEG: tuple[float, ...] = tuple(45.0 * i for i in range(8))
PERIODIC_EPISODES = 2


def periodic_metrics(result: Mapping[str, Any]) -> dict[str, float]:
  """The ``eval/*`` scalars of one :func:`evaluate_setting` block (None -> NaN): velocity tracking over the
  grid and at <= 1.5 m/s, falls, the mean root height per target class (sit, walk, jump) and the walk and
  jump apexes, the four switch times and the stick square's errors."""
  nan = float("nan")
  value = lambda v: nan if v is None else float(v)  # noqa: E731
  sit, walk, jump = height_class_keys(result["height"])
  out = {"eval/velocity_tracking": value(result["mean_velocity_tracking_reward"]),
         "eval/velocity_tracking_le_1_5": value(result["mean_velocity_tracking_reward_le_1_5"]),
         "eval/fall_fraction": value(result["fall_fraction"]),
         "eval/height_sit": value(result["height"][sit]), "eval/height_walk": value(result["height"][walk]),
         "eval/apex_walk": value(result["height_apex"][walk]), "eval/apex_jump": value(result["height_apex"][jump])}
  out.update({f"eval/switch_{name}_s": value(t) for name, t in result["switch_times"].items()})
  for path, block in result.get("stick", {}).items():
    out[f"eval/{path}_speed_error_m_s"] = value(block["speed_error_m_s"])
    out[f"eval/{path}_heading_error_deg"] = value(block["heading_error_deg"])
    out[f"eval/{path}_stalled_s"] = value(block["stalled_s"])
  return out


class PeriodicEvaluator:
  """The evaluation hook of ``train-gait --eval-every``: :func:`evaluate_setting` under the protocol's
  randomization (``episodes`` draws per command) on a coarser grid (every 45 deg; the speeds, the
  height test, the switches and the stick square as in the full evaluation), its rollouts compiled once for
  the run. Called with the state's policy (vqloco.training.gait.LoadedGaitPolicy); returns the
  :class:`~vqloco.training.host_loop.Evaluation` of :func:`periodic_metrics` (the block is the record)."""

  def __init__(self, episodes: int = PERIODIC_EPISODES, seed: int = 0, config: GaitEvalConfig | None = None):
    self.config = config or GaitEvalConfig(directions_deg=PERIODIC_DIRECTIONS_DEG, episodes=episodes, seed=seed)
    self._compiled: dict = {}

  def __call__(self, policy: gait_lib.LoadedGaitPolicy) -> host_loop.Evaluation:
    block = evaluate_setting(policy, self.config, randomization=True, compiled=self._compiled)
    metrics = periodic_metrics(block)
    return host_loop.Evaluation(metrics, {"metrics": metrics, "grid": block["grid"], "height": block["height"],
                                          "height_apex": block["height_apex"], "stick": block.get("stick")})


def evaluate_gait(
    run_dir: str | Path,
    *,
    json_path: str | Path | None = None,
    out_dir: str | Path | None = None,
    config: GaitEvalConfig | None = None,
    step: int | None = None,
    randomization: Sequence[bool] = (True, False),
) -> dict[str, Any]:
  """Evaluates a stage-2 run (module docstring) and returns the result dict.

  Args:
    run_dir: a train-gait run directory or ``pretrained:NAME``.
    json_path: where to write the JSON (optional).
    out_dir: where to write ``grid.csv`` and ``fig9_velocity_tracking.png`` (optional).
    config: grid, horizon, episodes and stick path (default: the paper's grid, 5 s, 4 episodes, the square).
    step: the checkpoint step (default: the latest).
    randomization: the settings to run: True = the protocol's randomization (the headline, top-level keys),
      False = off (under ``"nominal"`` when both run).

  Returns:
    ``{"grid": [{"speed", "direction_deg", "reward"}], "mean_velocity_tracking_reward",
    "mean_velocity_tracking_reward_le_1_5", "mean_context_reward", "fall_fraction", "height": {target m: mean
    root height m}, "height_apex": {target m: apex m}, "height_separated", "switch": {...}, "switch_times",
    "stick": {"square": {"speed_error_m_s", "heading_error_deg", "stalled_s", "fell"}}, "nominal": {the
    same keys}, "meta"}`` (``meta["randomization"]``: ``"protocol"`` or False; ``"protocol_randomization"`` and
    whether the run trained under it, ``"trained_randomization_is_protocol"``).

  Raises:
    FileNotFoundError / ValueError: not a stage-2 run with a checkpoint, no setting, or an output path that
      cannot be written (all checked before any rollout).
  """
  config = config or GaitEvalConfig()
  settings = evaluate.randomization_settings(randomization)
  if json_path is not None:
    outputs.check_output_file(json_path, "evaluation JSON", (".json",))
  if out_dir is not None:
    outputs.check_output_folder(out_dir, "output folder")
  run_dirs.check_trained_run(run_dir, run_dirs.STAGE2)
  policy = gait_lib.load_gait_policy(run_dir, step)
  blocks = {on: evaluate_setting(policy, config, on) for on in settings}
  headline = True in blocks
  result = dict(blocks[headline])
  num_envs = result.pop("num_envs")
  if headline and False in blocks:
    result["nominal"] = {k: v for k, v in blocks[False].items() if k != "num_envs"}
  robot = policy.run.env.robot
  result["meta"] = {"run_dir": str(run_dir), "step": policy.step, "seconds": config.seconds, "num_envs": num_envs,
                    "randomization": "protocol" if headline else False,
                    "episodes": config.episodes if headline else 1,
                    "settings": ["protocol" if on else "off" for on in settings],
                    "protocol_randomization": dataclasses.asdict(evaluate.protocol_randomization(robot)),
                    "trained_randomization_is_protocol":
                        evaluate.trained_under_protocol(policy.run.env.randomization, robot),
                    "protocol_reward": dataclasses.asdict(PROTOCOL_REWARD),
                    "trained_reward_is_protocol": policy.run.env.reward == PROTOCOL_REWARD}
  if out_dir is not None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_grid_csv(result["grid"], out / "grid.csv")
    grids = {("randomized (protocol)" if on else "nominal"): blocks[on]["grid"] for on in settings}
    result["meta"]["figure"] = str(plot_polar_grids(grids, out / "fig9_velocity_tracking.png"))
  if json_path is not None:
    fileio.write_text_atomic(json_path, json.dumps(result, indent=2) + "\n")
  return result
