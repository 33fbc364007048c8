"""The stage-1 PPO iteration on the sharded core (vqloco.learning.sharded_ppo): ``make_train(config, env, nets)``.

One jitted iteration (:func:`train_step`) = rollout of the VQ policy (Gaussian actions of the decoder) ->
GAE -> ``update_epochs`` x :func:`sgd_step` (the core's shuffled epoch of :func:`minibatch_step`: the stage-1
objective vqloco.learning.ppo.compute_ppo_loss, then the optional EMA codebook update) -> observation
statistics update -> optional dead-code re-init -> the env's sampler hook. The host loop
(vqloco.training.host_loop) around :attr:`Trainer.step` does logging, evaluation and checkpoints.

Env contract: the core's (vqloco.learning.sharded_ppo), with ``obs`` in a layout
``vqloco.networks.make_observation`` accepts, plus an optional ``teacher_action(proprio [..., P], future
[..., F]) -> [..., A]``: a teacher's action in the policy's units, needed when ``ppo.teacher_coef`` > 0
(kickstarting).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from vqloco.learning import ppo as ppo_lib
from vqloco.learning import sharded_ppo as core
from vqloco.learning.sharded_ppo import AXIS, Transition, adapt_learning_rate, make_optimizer  # noqa: F401
from vqloco.networks import policy as policy_lib
from vqloco.networks import vq
from vqloco.training.config import TrainConfig


@struct.dataclass
class LearnerState:
  """What the SGD steps update (``normalizer`` is read-only there)."""

  params: policy_lib.Params
  opt_state: optax.OptState
  normalizer: Any  # brax RunningStatisticsState or None
  ema: vq.EMAState | None
  key: jax.Array


@struct.dataclass
class TrainState:
  """The whole training state; ``env_state`` and the episode accumulators [B] are split over devices."""

  learner: LearnerState
  env_state: Any
  episode_return: jnp.ndarray
  episode_length: jnp.ndarray
  iteration: jnp.ndarray  # int32 scalar


def rollout(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, env: Any, learner: LearnerState,
    state: TrainState, key: jax.Array,
) -> tuple[TrainState, Transition]:
  """Runs the policy for ``unroll_length`` steps on this device's envs; returns the [T, B] transitions
  (``policy``: a :class:`~vqloco.networks.policy.ActionSample` per step)."""
  params, normalizer = learner.params, learner.normalizer

  def act(obs, keys):
    out = nets.apply(params, normalizer, obs)
    noise = jax.vmap(lambda k: jax.random.normal(k, (nets.action_size,)))(keys)
    action = out.mean + out.std * noise
    log_prob = nets.distribution.log_prob((out.mean, out.std), action)
    return action, policy_lib.ActionSample(action, log_prob, out.mean, out.std, out.quantized.index)

  return core.rollout(
      cfg.ppo, env, state, key, act=act,
      observe=lambda obs: policy_lib.make_observation(obs, nets.observation_sizes[0]),
      value=lambda obs: nets.value_apply(params, normalizer, obs),
  )


def make_batch(
    cfg: TrainConfig, data: Transition, teacher: jnp.ndarray | None = None, weight: jnp.ndarray | None = None
) -> ppo_lib.PPOBatch:
  """GAE on the [T, B] rollout, flattened to [T * B] samples; ``teacher`` [T, B, A] actions and the scalar
  ``weight`` feed the optional kickstarting term."""
  targets, advantages = core.compute_advantages(cfg.ppo, data)
  flat, record = core.flatten_time, data.policy
  return ppo_lib.PPOBatch(
      obs=jax.tree.map(flat, data.obs), action=flat(record.action), log_prob=flat(record.log_prob),
      mean=flat(record.mean), std=flat(record.std), value=flat(data.value), advantage=flat(advantages),
      target=flat(targets),
      teacher=None if teacher is None else ppo_lib.TeacherTargets(flat(teacher), jnp.full(flat(targets).shape, weight)),
  )


def minibatch_step(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, carry: LearnerState, batch: ppo_lib.PPOBatch
) -> tuple[LearnerState, dict[str, jnp.ndarray]]:
  """One gradient step on a (per-device) minibatch [N_mb] (gradients averaged over devices), then the EMA
  codebook update when ``vq.ema`` is on."""
  def loss(params):
    return ppo_lib.compute_ppo_loss(params, carry.normalizer, batch, nets=nets, coefs=cfg.loss_config(),
                                    axis_name=AXIS)

  hold = None if batch.teacher is None else batch.teacher.weight[0] > 0
  learner, metrics = core.gradient_step(cfg.ppo, loss, carry, hold)
  if cfg.vq.ema:
    # Assignments of the pre-update encoder (the ones the loss just used) drive the EMA codebook.
    z = nets.encode(carry.params, nets.normalize(carry.normalizer, batch.obs))
    index = vq.nearest_code(z, carry.params["codebook"])
    codebook, ema = vq.ema_update(carry.ema, z, index, cfg.vq.ema_decay, cfg.vq.ema_eps, AXIS)
    learner = learner.replace(params={**learner.params, "codebook": codebook}, ema=ema)
  return learner, metrics


def sgd_step(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, carry: LearnerState, batch: ppo_lib.PPOBatch
) -> tuple[LearnerState, dict[str, jnp.ndarray]]:
  """One epoch: the core's device-count-independent minibatch split, scanned with :func:`minibatch_step`."""
  return core.sgd_epoch(cfg.ppo, carry, batch, lambda c, mb: minibatch_step(cfg, nets, c, mb))


def reinit_dead_codes(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, learner: LearnerState,
    obs: policy_lib.Observation, counts: jnp.ndarray, key: jax.Array,
) -> tuple[LearnerState, jnp.ndarray]:
  """Moves the codes the rollout never chose onto encoder outputs of random rollout samples [N] obs."""
  key_env, key_time, key_codes = jax.random.split(key, 3)
  unroll, num_codes = cfg.ppo.unroll_length, nets.num_codes
  num_local = obs.proprio.shape[0] // unroll
  # Candidates are drawn by global (env, step) index with a replicated key; the device holding each one
  # contributes it and a psum shares it, so the result is replicated and device-count independent.
  env = jax.random.randint(key_env, (num_codes,), 0, cfg.ppo.num_envs) - core.global_env_ids(num_local)[0]
  step = jax.random.randint(key_time, (num_codes,), 0, unroll)
  mine = (env >= 0) & (env < num_local)
  sample = jax.tree.map(lambda x: x[step * num_local + jnp.clip(env, 0, num_local - 1)], obs)
  z = nets.encode(learner.params, nets.normalize(learner.normalizer, sample))
  z = jax.lax.psum(jnp.where(mine[:, None], z, 0.0), AXIS)
  codebook, dead = vq.reinit_dead_codes(
      key_codes, learner.params["codebook"], counts, z, cfg.vq.dead_code_threshold, cfg.vq.dead_code_noise
  )
  ema = vq.reset_ema_codes(learner.ema, codebook, dead) if learner.ema is not None else None
  learner = learner.replace(params={**learner.params, "codebook": codebook}, ema=ema)
  return learner, jnp.sum(dead).astype(jnp.float32)


def train_step(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, env: Any, state: TrainState
) -> tuple[TrainState, dict[str, jnp.ndarray]]:
  """One iteration on this device's shard (run under ``shard_map`` over ``AXIS``)."""
  key_rollout, key_reinit, key_next = jax.random.split(state.learner.key, 3)
  learner = state.learner.replace(key=key_next)
  state, data = rollout(cfg, nets, env, learner, state, key_rollout)
  teacher = None
  if cfg.ppo.teacher_coef > 0:
    teacher = env.teacher_action(data.obs.proprio, data.obs.future)
  batch = make_batch(cfg, data, teacher, core.teacher_weight(cfg.ppo, state.iteration))
  learner, sgd_metrics = core.run_epochs(cfg.ppo, learner, lambda c: sgd_step(cfg, nets, c, batch))
  metrics = {**core.rollout_metrics(data), **sgd_metrics}
  learner = core.update_normalizer(learner, data.obs)
  counts = vq.code_counts(data.policy.code_index, nets.num_codes, axis_name=AXIS)
  metrics.update(vq.codebook_metrics(counts))
  if cfg.vq.dead_code_reinit:
    learner, metrics["vq/reinit_codes"] = reinit_dead_codes(cfg, nets, learner, batch.obs, counts, key_reinit)
  env_state = core.update_env_sampler(env, state.env_state)
  state = state.replace(learner=learner, env_state=env_state, iteration=state.iteration + 1)
  return state, metrics


def init_train_state(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, env: Any, key: jax.Array
) -> TrainState:
  """Fresh params, optimizer, normalizer, EMA statistics and ``num_envs`` reset envs (global batch)."""
  key_params, key_env, key_learner = jax.random.split(key, 3)
  del key
  params = nets.init(key_params)
  env_state = core.reset_envs(env, key_env, cfg.ppo.num_envs)
  normalizer = None
  if cfg.ppo.normalize_observations:
    obs = policy_lib.make_observation(env_state.obs, nets.observation_sizes[0])
    normalizer = core.init_normalizer(obs)
  learner = LearnerState(
      params=params, opt_state=make_optimizer(cfg.ppo).init(params), normalizer=normalizer,
      ema=vq.init_ema_state(params["codebook"]) if cfg.vq.ema else None, key=key_learner,
  )
  zeros = jnp.zeros(cfg.ppo.num_envs)
  return TrainState(
      learner=learner, env_state=env_state, episode_return=zeros, episode_length=zeros,
      iteration=jnp.zeros((), jnp.int32),
  )


state_specs = core.state_specs


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity (holds functions)
class Trainer:
  """What :func:`make_train` returns. ``trainer(key)`` is the pure whole run; the rest serve a host loop.

  Attributes:
    config, env, nets: the inputs.
    mesh: the 1-D device mesh.
    init: jitted key -> TrainState, already laid out over the mesh.
    step: jitted TrainState -> (TrainState, metrics); donates its input.
    iteration: the un-jitted sharded iteration (compose it under your own jit/scan).
  """

  config: TrainConfig
  env: Any
  nets: policy_lib.VQPolicyNetworks
  mesh: jax.sharding.Mesh
  init: Callable[[jax.Array], TrainState]
  step: Callable[[TrainState], tuple[TrainState, dict]]
  iteration: Callable[[TrainState], tuple[TrainState, dict]]

  def __call__(self, key: jax.Array) -> tuple[TrainState, dict[str, jnp.ndarray]]:
    """Pure: init + ``num_iterations`` iterations; metrics stacked to [num_iterations]."""
    state = init_train_state(self.config, self.nets, self.env, key)
    return jax.lax.scan(lambda s, _: self.iteration(s), state, None, length=self.config.ppo.num_iterations)


def check_env(env: Any, nets: policy_lib.VQPolicyNetworks, cfg: TrainConfig | None = None,
              devices: list | None = None) -> None:
  """Checks the env contract (the core's, plus observation sizes that match ``nets``); raises ValueError."""
  cfg = cfg or TrainConfig()
  core.check_env_contract(env, cfg.ppo, devices or jax.devices()[:1])
  adapt = lambda key: policy_lib.make_observation(env.reset(key).obs, nets.observation_sizes[0])  # noqa: E731
  sizes = tuple(int(x.shape[-1]) for x in jax.eval_shape(adapt, jax.random.PRNGKey(0)))
  if sizes != tuple(nets.observation_sizes):
    raise ValueError(
        f"env {type(env).__name__}: observation sizes (proprio, future, critic) = {sizes} but the "
        f"networks expect {tuple(nets.observation_sizes)}"
    )
  if cfg.ppo.teacher_coef > 0 and not hasattr(env, "teacher_action"):
    raise ValueError(f"config ppo.teacher_coef > 0 but env {type(env).__name__} has no teacher_action")


def make_train(
    config: TrainConfig, env: Any, nets: policy_lib.VQPolicyNetworks, devices: list | None = None
) -> Trainer:
  """Builds the training functions for ``env`` (see the module docstring for the env contract).

  Args:
    config: training configuration.
    env: a Brax-API env (single instance; vmapped here).
    nets: the stage-1 networks (observation sizes must match the env).
    devices: devices to shard over; default the first ``ppo.num_devices`` (0: all) of ``jax.devices()``.

  Raises:
    ValueError: on an env that breaks the contract or a batch that does not split over the devices.
  """
  devices = core.select_devices(config.ppo, devices)
  check_env(env, nets, config, devices)
  sharded = core.shard_iteration(
      lambda key: init_train_state(config, nets, env, key), lambda s: train_step(config, nets, env, s), devices
  )
  return Trainer(config=config, env=env, nets=nets, mesh=sharded.mesh, init=sharded.init, step=sharded.step,
                 iteration=sharded.iteration)
