"""Stage-2 training: gait activation with the frozen stage-1 decoder and an adversarial reward (paper Sec. II-C).

:func:`train_gait_activation` loads the stage-1 run (its networks, parameters and normaliser; the codebook,
decoder and s^p statistics become the constant :class:`~vqloco.networks.context.FrozenDecoder`), the demos
file (vqloco.training.demo_pairs), builds the gait env (vqloco.envs.gait_activation, actuation copied from the
stage-1 run), the context encoder / value (vqloco.networks.context) and the discriminator, and runs the
host loop (vqloco.training.host_loop) around the jitted iteration of vqloco.training.gait_ppo:
progress bar, ``metrics.csv`` + TensorBoard, atomic orbax checkpoints of the whole state (params,
optimizer, discriminator and its optimizer, normalisers, frozen decoder, env states, PRNG key, iteration)
with the run config JSON. ``resume=True`` continues from the latest checkpoint; the result equals an
uninterrupted run's (bitwise on CPU).

Run directory::

    config.json     {"format": 2, "kind": "gait_activation", "train", "env", "network_kwargs",
                     "discriminator_kwargs", "stage1": {"run_dir", "step", "network_kwargs"},
                     "demos": {"path", "pairs"}}
    checkpoints/    vqloco.training.checkpoint
    metrics.csv, tb/, summary.json
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.acme import running_statistics

from vqloco import distributed, interrupt, paths
from vqloco import robot as robot_lib
from vqloco.envs import gait_activation as gait_env
from vqloco.envs import base as env_base
from vqloco.envs import observations
from vqloco.motion import gaits
from vqloco.motion import kinematics as kin
from vqloco.networks import context as context_lib
from vqloco.networks import discriminator as disc_lib
from vqloco.training import checkpoint, demo_pairs as demos_lib, host_loop, policy_io
from vqloco.training.gait_config import GaitTrainConfig, check_env_matches_stage1, gait_env_config_from_dict
from vqloco.training.gait_config import gait_env_config_from_stage1
from vqloco.training.gait_ppo import DemoPairs, demo_sampling_cdf, make_gait_train
from vqloco.validate import run_dirs

RUN_KIND = "gait_activation"
PROGRESS_KEYS = ("train/episode_return", "reward/reward_context", "reward/adversarial", "amp/real_accuracy",
                 "vq/perplexity", "train/env_steps_per_s")
# A run saved before a training option existed ran with its default: resuming it with the default is allowed.
RUN_CONFIG_DEFAULTS = {"train": GaitTrainConfig().to_dict(),
                       "env": policy_io.env_config_to_dict(gait_env.default_gait_config())}


@dataclasses.dataclass(frozen=True)
class GaitRunConfig:
  """``run_dir/config.json`` of a stage-2 run (module docstring)."""

  train: GaitTrainConfig
  env: gait_env.GaitActivationEnvConfig
  network_kwargs: dict[str, Any]
  discriminator_kwargs: dict[str, Any]
  stage1: dict[str, Any]
  demos: dict[str, Any]

  def to_dict(self) -> dict[str, Any]:
    return {"format": policy_io.RUN_FORMAT, "kind": RUN_KIND, "train": self.train.to_dict(),
            "env": policy_io.env_config_to_dict(self.env),
            "network_kwargs": checkpoint.to_json_dict(self.network_kwargs),
            "discriminator_kwargs": checkpoint.to_json_dict(self.discriminator_kwargs),
            "stage1": checkpoint.to_json_dict(self.stage1), "demos": checkpoint.to_json_dict(self.demos)}

  @classmethod
  def from_dict(cls, values: Mapping[str, Any], where: str = "gait run config") -> "GaitRunConfig":
    """Parses :meth:`to_dict`'s layout; raises ValueError naming what is missing."""
    values = policy_io.upgrade_run_config(values)
    if values.get("kind") != RUN_KIND:
      raise ValueError(f"{where}: kind {values.get('kind')!r}, expected {RUN_KIND!r} (not a train-gait run)")
    fields = ("train", "env", "network_kwargs", "discriminator_kwargs", "stage1", "demos")
    missing = [k for k in fields if k not in values]
    if missing:
      raise ValueError(f"{where}: missing field(s) {missing}")
    return cls(train=GaitTrainConfig.from_dict(values["train"]), env=gait_env_config_from_dict(values["env"]),
               network_kwargs=dict(values["network_kwargs"]),
               discriminator_kwargs=dict(values["discriminator_kwargs"]), stage1=dict(values["stage1"]),
               demos=dict(values["demos"]))

  @property
  def stage1_nets(self):
    return policy_io.networks_from_kwargs(self.stage1["network_kwargs"])


def load_gait_run_config(run_dir: str | Path) -> GaitRunConfig:
  """Reads a stage-2 ``run_dir/config.json`` (FileNotFoundError / ValueError on a missing or bad one)."""
  return GaitRunConfig.from_dict(checkpoint.read_run_config(run_dir), str(Path(run_dir) / "config.json"))


def make_networks(run: GaitRunConfig) -> tuple[context_lib.ContextPolicyNetworks, disc_lib.DiscriminatorNetworks]:
  """The context / value networks and the discriminator of a run config."""
  nets = context_lib.make_context_networks(run.stage1_nets, **run.network_kwargs)
  return nets, disc_lib.make_discriminator_networks(**run.discriminator_kwargs)


def _build_run(config: GaitTrainConfig, env: gait_env.GaitActivationEnv, stage1: "_Stage1", demos_path: Path,
               num_pairs: int) -> GaitRunConfig:
  p, net = stage1.nets.observation_sizes[0], config.network
  sizes = env.observation_size
  if sizes["state"][0] != p:
    raise ValueError(f"gait env s^p has {sizes['state'][0]} values, the stage-1 networks expect {p}")
  network_kwargs = dict(context_size=sizes["context"][0], critic_size=sizes["privileged_state"][0],
                        encoder_hidden=list(net.encoder_hidden), value_hidden=list(net.value_hidden),
                        activation=net.activation, logits_init_scale=net.logits_init_scale)
  disc_kwargs = dict(proprio_size=p, action_size=stage1.nets.action_size, hidden_sizes=list(config.amp.hidden))
  shipped = str(stage1.run_dir).startswith(paths.PRETRAINED_PREFIX)  # recorded by name, not install path
  stage1_info = {"run_dir": str(stage1.run_dir) if shipped else str(Path(stage1.run_dir).resolve()),
                 "step": stage1.policy.step,
                 "network_kwargs": stage1.nets.kwargs}
  return GaitRunConfig(train=config, env=env.config, network_kwargs=network_kwargs,
                       discriminator_kwargs=disc_kwargs, stage1=stage1_info,
                       demos={"path": str(demos_path.resolve()), "pairs": num_pairs})


@dataclasses.dataclass(frozen=True)
class _Stage1:
  run_dir: str | Path  # a path or pretrained:NAME
  policy: policy_io.LoadedPolicy

  @property
  def nets(self):
    return self.policy.nets


def frozen_from_policy(policy: policy_io.LoadedPolicy) -> context_lib.FrozenDecoder:
  """The frozen decoder of a loaded stage-1 policy."""
  return context_lib.make_frozen_decoder(policy.params, policy.normalizer, policy.nets.observation_sizes[0])


def demo_height_classes(context: np.ndarray) -> np.ndarray:
  """[N] index into vqloco.motion.gaits.HEIGHT_CLASS_NAMES of the target height nearest each context's [N, 6] (s^c)."""
  heights = np.asarray(gaits.TARGET_HEIGHTS)
  return np.abs(np.asarray(context)[:, gait_env.CONTEXT_TARGET_HEIGHT, None] - heights).argmin(axis=1)


def make_demo_pairs(demo_data: demos_lib.Demos, config: GaitTrainConfig, path: Path, num_codes: int) -> DemoPairs:
  """The device-ready demos: pairs, the real-draw distribution and, when kickstarting, codes and contexts.

  Raises:
    ValueError: kickstarting (``ppo.teacher_coef`` > 0) with a demos file that has no codes and contexts, or
      codes outside the stage-1 codebook.
  """
  cdf = demo_sampling_cdf(demo_data.gait, config.amp.balance_gaits)
  if config.ppo.teacher_coef <= 0:
    return DemoPairs(demo_data.proprio, demo_data.action, cdf)
  if demo_data.code is None:
    raise ValueError(f"config ppo.teacher_coef > 0 kickstarts from the demos' stage-1 codes, but demos file "
                     f"{path} has no 'code' / 'context' arrays; re-record it with `vqloco record-demos`")
  if int(demo_data.code.max()) >= num_codes:
    raise ValueError(f"demos file {path}: 'code' holds index {int(demo_data.code.max())}, the stage-1 codebook "
                     f"has {num_codes} codes")
  height_class = demo_height_classes(demo_data.context)
  include = None
  if set(config.kickstart_heights) != set(gaits.HEIGHT_CLASS_NAMES):
    include = np.isin(height_class, [gaits.HEIGHT_CLASS_NAMES.index(n) for n in config.kickstart_heights])
    if not include.any():
      raise ValueError(f"config kickstart_heights {list(config.kickstart_heights)}: demos file {path} has no pair "
                       f"commanding those heights")
  code_cdf = None
  if config.kickstart_balance_targets or include is not None:  # per commanded height class
    code_cdf = demo_sampling_cdf(height_class, config.kickstart_balance_targets, include)
  return DemoPairs(demo_data.proprio, demo_data.action, cdf, demo_data.code, demo_data.context, code_cdf)


def make_start_states(demo_data: demos_lib.Demos, config: GaitTrainConfig, path: Path,
                      robot: robot_lib.RobotModel) -> gait_env.StartStates | None:
  """The demo starts of ``config`` (``demo_start_probability`` of the pairs commanding
  ``demo_start_heights``, each class with the same total probability) for ``robot`` (the env's), or None
  when off.

  Raises:
    ValueError: starts asked for from a demos file without ``qpos`` / ``qvel`` / ``context``, with state sizes
      other than the robot's, or with no pair commanding those heights.
  """
  if config.demo_start_probability <= 0:
    return None
  if demo_data.qpos is None or demo_data.context is None:
    raise ValueError(f"config demo_start_probability > 0 starts episodes from the demos' recorded states, but "
                     f"demos file {path} has no 'qpos' / 'qvel' / 'context' arrays; re-record it with "
                     "`vqloco record-demos`")
  model = robot.model
  if demo_data.qpos.shape[1] != model.nq or demo_data.qvel.shape[1] != model.nv:
    raise ValueError(f"demos file {path}: 'qpos' / 'qvel' have {demo_data.qpos.shape[1]} / "
                     f"{demo_data.qvel.shape[1]} columns, the robot has nq={model.nq}, nv={model.nv}")
  height_class = demo_height_classes(demo_data.context)
  include = np.isin(height_class, [gaits.HEIGHT_CLASS_NAMES.index(n) for n in config.demo_start_heights])
  if not include.any():
    raise ValueError(f"config demo_start_heights {list(config.demo_start_heights)}: demos file {path} has no "
                     "pair commanding those heights")
  rows = np.flatnonzero(include)
  cdf = demo_sampling_cdf(height_class[rows], True)
  layout = observations.ObservationLayout(robot.num_joints)
  history = layout.history * layout.proprio_state_size
  proprio = demo_data.proprio[rows]
  context = demo_data.context[rows]
  quat = demo_data.qpos[rows, robot.root_qpos_adr + 3 : robot.root_qpos_adr + 7]
  heading = np.asarray(kin.yaw_of_quat(jnp.asarray(quat)))
  target = context[:, 3:5]  # target velocity in the heading frame (gait_env.compute_context)
  command = np.stack([np.mod(heading + np.arctan2(target[:, 1], target[:, 0]), 2.0 * np.pi),
                      np.linalg.norm(target, axis=1), context[:, gait_env.CONTEXT_TARGET_HEIGHT]], axis=1)
  return gait_env.StartStates(
      qpos=demo_data.qpos[rows], qvel=demo_data.qvel[rows],
      proprio_history=proprio[:, :history].reshape(len(rows), layout.history, layout.proprio_state_size),
      action_history=proprio[:, history:].reshape(len(rows), layout.history, robot.num_joints),
      command=command.astype(np.float32), cdf=cdf, probability=float(config.demo_start_probability))


def train_gait_activation(
    config: GaitTrainConfig,
    stage1_run: str | Path,
    *,
    demos: str | Path,
    run_dir: str | Path,
    iterations: int | None = None,
    minutes: float | None = None,
    resume: bool = False,
    progress: bool = True,
    env_config: gait_env.GaitActivationEnvConfig | None = None,
    stop: interrupt.StopRequest | None = None,
    eval_every: int = 0,
    evaluate: Callable[["LoadedGaitPolicy"], host_loop.Evaluation] | None = None,
    init_from: str | Path | None = None,
) -> dict[str, Any]:
  """Trains the stage-2 context encoder (module docstring) and returns a run summary. The run directory,
  the stage-1 run, the demos and the device split are checked before anything is written.

  Args:
    config: training config (``ppo.num_iterations`` is the default budget).
    stage1_run: the stage-1 run directory whose decoder and codebook are frozen.
    demos: the demos ``.npz`` of :func:`vqloco.training.demo_pairs.record_demos`.
    run_dir: the stage-2 run directory (created; must not hold a run unless ``resume``).
    iterations: stop after this many iterations in total; minutes: after this much wall time in this call.
    resume: continue from the latest checkpoint (same config, stage-1 run and demos required).
    progress: show the progress bar.
    env_config: gait env settings (default: the paper's with the stage-1 run's actuation and randomization).
    stop: when set (vqloco.interrupt), training ends at the next iteration boundary and saves.
    eval_every: iterations between calls of ``evaluate`` (0: never); evaluate: the evaluation hook, called
      with the state's policy (e.g. vqloco.training.gait_eval.PeriodicEvaluator); its ``eval/*`` metrics are
      logged with the iteration's.
    init_from: a new run starts from this stage-2 run's latest checkpoint (:func:`warm_start`), which must
      be over the same stage-1 checkpoint.

  Returns:
    ``{"run_dir", "iterations", "start_iteration", "env_steps", "walltime_s", "checkpoint_step", "metrics",
    "stopped_by"}``, also written to ``run_dir/summary.json``.

  Raises:
    FileExistsError: ``run_dir`` holds a run and ``resume`` is False.
    FileNotFoundError: missing stage-1 run or demos file.
    ValueError: bad budget, config, demos, or a resume with a different config.
  """
  iterations, seconds = host_loop.budget(config.ppo.num_iterations, iterations, minutes)
  if isinstance(eval_every, bool) or not isinstance(eval_every, int) or eval_every < 0:
    raise ValueError(f"eval_every must be an int >= 0, got {eval_every!r}")
  if eval_every and evaluate is None:
    raise ValueError("eval_every > 0 needs an evaluate hook (e.g. vqloco.training.gait_eval.PeriodicEvaluator())")
  run_dir = Path(run_dir)
  run_dirs.check_training_run_dir(run_dir, resume, run_dirs.STAGE2)
  run_dirs.check_trained_run(stage1_run, run_dirs.STAGE1, "stage-1 run")
  if init_from is not None:
    run_dirs.check_trained_run(init_from, run_dirs.STAGE2, "--init-from")
  stage1 = _Stage1(stage1_run, policy_io.load_policy(stage1_run))
  env_cfg = env_config or gait_env_config_from_stage1(stage1.policy.run.env)
  check_env_matches_stage1(env_cfg, stage1.policy.run.env)
  p, a = stage1.nets.observation_sizes[0], stage1.nets.action_size
  demo_data = demos_lib.load_demos(demos, proprio_size=p, action_size=a)
  physics = env_base.physics_for(env_cfg)
  starts = make_start_states(demo_data, config, Path(demos), physics.robot)
  env = gait_env.GaitActivationEnv(env_cfg, physics, starts)
  run = _build_run(config, env, stage1, Path(demos), len(demo_data))
  nets, disc_nets = make_networks(run)
  trainer = make_gait_train(config, env, nets, disc_nets, frozen_from_policy(stage1.policy))  # checks devices
  pairs = distributed.replicate(make_demo_pairs(demo_data, config, Path(demos), stage1.nets.num_codes),
                                trainer.mesh)
  start_step = host_loop.prepare_run_dir(run_dir, run.to_dict(), resume, defaults=RUN_CONFIG_DEFAULTS,
                                          upgrade=policy_io.upgrade_run_config)
  if start_step is None and init_from is not None:
    fresh = trainer.init(jax.random.PRNGKey(config.seed))
    state, start, extra = warm_start(fresh, init_from, run)
    state = host_loop.lay_out_like(state, fresh)
  else:
    state, start, extra = host_loop.initial_state(trainer.init, config.seed, run_dir, start_step is not None,
                                                  run.to_dict(), RUN_CONFIG_DEFAULTS, policy_io.upgrade_run_config)
  loop = host_loop.LoopConfig(
      run_dir=run_dir, run_config=run.to_dict(), steps_per_iteration=config.ppo.num_envs * config.ppo.unroll_length,
      checkpoint_every=config.checkpoint_every, eval_every=eval_every, progress_keys=PROGRESS_KEYS,
      progress=progress,
  )
  hook = None
  if evaluate is not None:
    hook = lambda s: evaluate(policy_of_state(run, nets, s))  # noqa: E731
  return host_loop.run_training(loop, lambda s: trainer.step(s, pairs), state, start, extra, iterations, seconds,
                                hook, stop=stop, resumed=start_step is not None)


def policy_of_state(run: GaitRunConfig, nets: context_lib.ContextPolicyNetworks, state: Any) -> "LoadedGaitPolicy":
  """The policy of a (process-local) training state, as :func:`load_gait_policy` would load it."""
  normalizer = state.learner.normalizer if run.train.ppo.normalize_observations else None
  return LoadedGaitPolicy(run=run, step=int(np.asarray(jax.device_get(state.iteration))), nets=nets,
                          params=state.learner.params, normalizer=normalizer, frozen=state.frozen)


def warm_start(fresh: Any, source_run: str | Path, run: GaitRunConfig) -> tuple[Any, int, dict[str, Any]]:
  """``fresh`` (a new run's initial state) with the context encoder / value learner (parameters, optimizer,
  normaliser, key), the discriminator and the iteration of ``source_run``'s latest checkpoint; the envs and
  episode counters stay ``fresh``'s, and so does the frozen decoder, which must be the same stage-1 checkpoint.
  Returns (state, iteration, the source's extra JSON with its wall time and env steps).

  Raises:
    FileNotFoundError: no such run or checkpoint.
    ValueError: the source is over another stage-1 checkpoint, or its networks differ (shapes named).
  """
  source_run = Path(source_run)
  source = load_gait_run_config(source_run)
  mine, theirs = run.stage1, source.stage1
  if (str(mine["run_dir"]), int(mine["step"])) != (str(theirs["run_dir"]), int(theirs["step"])):
    raise ValueError(f"--init-from {source_run}: trained over stage 1 {theirs['run_dir']} step {theirs['step']}, "
                     f"this run is over {mine['run_dir']} step {mine['step']}; warm starts need the same decoder")
  saved, _ = checkpoint.load_checkpoint(source_run)
  step = checkpoint.latest_step(source_run)
  learner = policy_io.fill_like(fresh.learner, saved["learner"], f"{source_run} learner")
  disc = policy_io.fill_like(fresh.disc, saved["disc"], f"{source_run} discriminator")
  iteration = int(np.asarray(saved["iteration"]))
  state = fresh.replace(learner=learner, disc=disc, iteration=jnp.asarray(iteration, fresh.iteration.dtype))
  extra = checkpoint.load_extra_json(source_run, step) or {}
  return state, iteration, {"walltime_s": float(extra.get("walltime_s", 0.0)),
                            "env_steps": int(extra.get("env_steps", 0)), "warm_start": str(source_run)}


# --------------------------------------------------------------------------------------------- loading


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedGaitPolicy:
  """A trained stage-2 policy: ``act(obs, key, deterministic) -> (action [..., J], code index [...])``.

  ``obs`` is the gait env's observation dict, batched or not. Deterministic = the most likely code.

  Attributes:
    run: the run config; step: the checkpoint step; nets: the stage-2 networks; params, normalizer: the
    context encoder / value parameters and observation statistics; frozen: the frozen stage-1 decoder.
  """

  run: GaitRunConfig
  step: int
  nets: context_lib.ContextPolicyNetworks
  params: dict
  normalizer: Any
  frozen: context_lib.FrozenDecoder

  def __post_init__(self):
    object.__setattr__(self, "_act", jax.jit(self._sample, static_argnums=4))

  def _sample(self, params, normalizer, obs, key, deterministic):
    sample = context_lib.sample_codes(self.nets, params, normalizer, self.frozen,
                                      context_lib.make_gait_observation(obs), key, deterministic)
    return sample.action, sample.index

  def act(self, obs: Any, key: jax.Array | None = None, deterministic: bool = True):
    """(action [..., J], code index [...]) for gait env observations."""
    key = jax.random.PRNGKey(0) if key is None else key
    return self._act(self.params, self.normalizer, obs, key, bool(deterministic))


def load_gait_policy(run_dir: str | Path, step: int | None = None) -> LoadedGaitPolicy:
  """Rebuilds a stage-2 policy from ``run_dir/config.json`` and its latest (or ``step``) checkpoint alone, or
  from the ``policy.npz`` of a policy-only run directory (the shipped skills: ``pretrained:NAME``).

  Raises:
    FileNotFoundError: missing run directory, config or checkpoint.
    ValueError: not a stage-2 run, or a checkpoint without the expected leaves.
  """
  run_dir = paths.resolve_run_dir(run_dir, "stage2")
  run = load_gait_run_config(run_dir)
  nets, _ = make_networks(run)
  state = policy_io.load_policy_state(run_dir, step)
  if "learner" not in state or "frozen" not in state:
    raise ValueError(f"checkpoint of {run_dir} is not a stage-2 training state (no learner / frozen)")
  learner = state["learner"]
  params = policy_io.fill_like(jax.eval_shape(nets.init, jax.random.PRNGKey(0)), learner["params"],
                               f"{run_dir} params")
  p, x, c = nets.observation_sizes
  normalizer = None
  if learner.get("normalizer") is not None and run.train.ppo.normalize_observations:
    template = running_statistics.init_state(
        context_lib.GaitObservation(jnp.zeros(p), jnp.zeros(x), jnp.zeros(c)))
    normalizer = policy_io.fill_like(template, learner["normalizer"], f"{run_dir} normalizer")
  stage1_params = jax.eval_shape(nets.stage1.init, jax.random.PRNGKey(0))
  template = context_lib.make_frozen_decoder(stage1_params, None, p)
  frozen = policy_io.fill_like(template, state["frozen"], f"{run_dir} frozen decoder")
  step = int(np.asarray(jax.device_get(state["iteration"]))) if step is None else step
  return LoadedGaitPolicy(run=run, step=step, nets=nets, params=params, normalizer=normalizer, frozen=frozen)


def save_gait_policy_file(policy: LoadedGaitPolicy, path: str | Path) -> Path:
  """Writes a stage-2 policy's parameters, normaliser and frozen decoder as the ``policy.npz`` of a
  policy-only run directory (vqloco.training.policy_io.save_policy_trees)."""
  return policy_io.save_policy_trees(path, policy.step, {"params": policy.params, "normalizer": policy.normalizer,
                                                         "frozen": policy.frozen})

