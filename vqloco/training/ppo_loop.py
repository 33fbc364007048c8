"""The pure-functional PPO loop: ``make_train(config, env, nets) -> train(key)``.

One jitted iteration (:func:`train_step`) = rollout ``lax.scan`` over ``unroll_length`` -> GAE ->
``update_epochs`` x :func:`sgd_step` (shuffle, then ``lax.scan`` of :func:`minibatch_step`) -> observation
statistics update -> optional dead-code re-init -> the env's sampler hook. A thin host loop around
:meth:`Trainer.step` (not here) does logging, evaluation and checkpoints.

Env contract (Brax API, single env; the loop vmaps it):

* ``reset(key) -> State`` and ``step(state, action) -> State`` with ``obs`` in a layout
  ``vqloco.networks.make_observation`` accepts, ``reward``, ``done`` (termination or truncation) and
  ``metrics`` (dict of per-env scalars, averaged over the rollout; keys without a ``/`` get ``env/``;
  ``episode/*`` keys are per-episode values set at the step an episode ends, averaged over those episodes).
* The env auto-resets inside ``step``. ``truncation`` is 1 where ``done`` is a time-limit / end-of-clip
  cut, and ``final_obs`` holds the observation of the true next state before the reset (equal to ``obs``
  when not done) so truncated steps bootstrap from it. Each is read from ``State.info[name]`` or, failing
  that, a ``State`` attribute of that name (a typed field); both must exist from ``reset`` on.
* Optional ``teacher_action(proprio [..., P], future [..., F]) -> [..., A]``: a teacher's action in the
  policy's units, needed when ``ppo.teacher_coef`` > 0 (kickstarting).
* Optional ``update_sampler(state[, axis_name]) -> state``: called once per iteration, after the rollout,
  on the batched (per-device) env state, so the env can turn the episodes it finished into new
  prioritized-sampling scores. With several devices it must accept ``axis_name`` and ``jax.lax.psum`` its
  tallies over it, or each device's sampler would only see its own envs (make_train warns).

Data parallelism: the iteration runs under ``jax.shard_map`` over a 1-D mesh of ``num_devices`` devices
(``AXIS``). Envs are split over devices; params, optimizer, normalizer and key are replicated and kept
identical by averaging gradients and summing statistics over ``AXIS``. Randomness per env is keyed by the
*global* env index, so the rollout does not depend on the device count; the
minibatches are assigned from global env ids too (:func:`minibatch_labels`), so a run on D devices
computes the same updates as on 1 device up to float summation order.

Forced CPU devices (``XLA_FLAGS=--xla_force_host_platform_device_count=2`` plus vqloco's
``--xla_cpu_enable_concurrency_optimized_scheduler=false``), measured on the 2-core dev machine with the
MJX imitation env: 16, 64 and 128 envs (up to 64 per device) run; 256 envs (128 per device) compile and
then never finish the first iteration (0 % CPU), also with ``--xla_cpu_multi_thread_eigen=false``,
``JAX_CPU_ENABLE_ASYNC_DISPATCH=false`` or gloo collectives. The toy env of the tests runs at 256. So
keep forced-CPU-device runs at <= 64 envs per device (make_train warns above); real accelerators are
unaffected by this XLA:CPU limitation.
"""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training.acme import running_statistics
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec as P

from vqloco.learning import ppo as ppo_lib
from vqloco.networks import policy as policy_lib
from vqloco.networks import vq
from vqloco.training.config import PPOConfig, TrainConfig, validate_devices

AXIS = "devices"
REQUIRED_INFO = ("truncation", "final_obs")
CPU_MAX_ENVS_PER_DEVICE = 64  # largest per-device batch seen to run on forced CPU devices (module docstring)


class Transition(NamedTuple):
  """One rollout step for every env, stacked by the scan to [T, B, ...]."""

  obs: policy_lib.Observation
  action: jnp.ndarray  # [B, A] raw sample
  log_prob: jnp.ndarray  # [B]
  mean: jnp.ndarray  # [B, A]
  std: jnp.ndarray  # [B, A]
  code_index: jnp.ndarray  # [B] int32
  value: jnp.ndarray | None  # [B] V(s_t); None inside the rollout scan, filled after it
  next_value: jnp.ndarray | None  # [B] V(true s_{t+1}); likewise
  reward: jnp.ndarray  # [B]
  termination: jnp.ndarray  # [B]
  truncation: jnp.ndarray  # [B]
  episode_return: jnp.ndarray  # [B] return of the episode ending here (valid where done)
  episode_length: jnp.ndarray  # [B]
  env_metrics: dict  # name -> [B]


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


def make_optimizer(ppo: PPOConfig) -> optax.GradientTransformation:
  """Adam after global-norm gradient clipping, with the learning rate as an injected hyperparameter."""
  updates_per_iteration = ppo.update_epochs * ppo.num_minibatches
  if ppo.lr_schedule == "linear":
    lr = optax.linear_schedule(ppo.learning_rate, 0.0, ppo.num_iterations * updates_per_iteration)
  else:
    lr = ppo.learning_rate

  def factory(learning_rate):
    return optax.chain(optax.clip_by_global_norm(ppo.max_grad_norm), optax.adam(learning_rate))

  return optax.inject_hyperparams(factory)(learning_rate=lr)


def adapt_learning_rate(ppo: PPOConfig, lr: jnp.ndarray, kl: jnp.ndarray) -> jnp.ndarray:
  """rsl_rl's adaptive rule: lr / 1.5 if KL > 2 desired, lr * 1.5 if KL < desired / 2, within bounds."""
  lr = jnp.where(kl > 2.0 * ppo.desired_kl, lr / 1.5, lr)
  lr = jnp.where(kl < 0.5 * ppo.desired_kl, lr * 1.5, lr)
  return jnp.clip(lr, ppo.min_learning_rate, ppo.max_learning_rate)


def minibatch_step(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, carry: LearnerState, batch: ppo_lib.PPOBatch
) -> tuple[LearnerState, dict[str, jnp.ndarray]]:
  """One gradient step on a (per-device) minibatch [N_mb]; gradients are averaged over devices."""
  grad_fn = jax.grad(ppo_lib.compute_ppo_loss, has_aux=True)
  grads, metrics = grad_fn(
      carry.params, carry.normalizer, batch, nets=nets, coefs=cfg.loss_config(), axis_name=AXIS
  )
  grads, metrics = jax.lax.pmean((grads, metrics), AXIS)
  opt_state = carry.opt_state
  if cfg.ppo.lr_schedule == "adaptive_kl":
    lr = adapt_learning_rate(cfg.ppo, opt_state.hyperparams["learning_rate"], metrics["train/kl"])
    if batch.teacher is not None:  # kickstarting moves the mean on purpose: hold the rate until it ends
      lr = jnp.where(batch.teacher_weight[0] > 0, cfg.ppo.learning_rate, lr)
    opt_state = opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": lr})
  updates, opt_state = make_optimizer(cfg.ppo).update(grads, opt_state, carry.params)
  params = optax.apply_updates(carry.params, updates)
  ema = carry.ema
  if cfg.vq.ema:
    # Assignments of the pre-update encoder (the ones the loss just used) drive the EMA codebook.
    z = nets.encode(carry.params, nets.normalize(carry.normalizer, batch.obs))
    index = vq.nearest_code(z, carry.params["codebook"])
    codebook, ema = vq.ema_update(ema, z, index, cfg.vq.ema_decay, cfg.vq.ema_eps, AXIS)
    params = {**params, "codebook": codebook}
  metrics = {
      **metrics,
      "train/learning_rate": opt_state.hyperparams["learning_rate"],
      "train/grad_norm": optax.tree.norm(grads),
  }
  return carry.replace(params=params, opt_state=opt_state, ema=ema), metrics


def minibatch_labels(
    key: jax.Array, env_ids: jnp.ndarray, unroll_length: int, num_minibatches: int
) -> jnp.ndarray:
  """[T, B] minibatch label of every sample, a function of the key and the *global* env ids only.

  Env i sends its steps sigma_i(t) (a random permutation of 0..T-1) to minibatch (sigma_i(t) + i T) mod M.
  The labels of a device's contiguous block of envs then cover consecutive integers, so every device
  holds exactly N_local / M samples of each minibatch, and the global minibatches are the same for any
  device count (the run matches the 1-device run up to float summation order).
  """
  sigma = jax.vmap(lambda i: jax.random.permutation(jax.random.fold_in(key, i), unroll_length))(env_ids)
  return ((sigma + env_ids[:, None] * unroll_length) % num_minibatches).T


def sgd_step(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, carry: LearnerState, batch: ppo_lib.PPOBatch
) -> tuple[LearnerState, dict[str, jnp.ndarray]]:
  """One epoch: split the per-device batch [T * B] into minibatches and scan :func:`minibatch_step`."""
  key_perm, key_next = jax.random.split(carry.key)
  carry = carry.replace(key=key_next)
  unroll, num_mb = cfg.ppo.unroll_length, cfg.ppo.num_minibatches
  num_samples = batch.advantage.shape[0]
  env_ids = _global_env_ids(num_samples // unroll)
  labels = minibatch_labels(key_perm, env_ids, unroll, num_mb).reshape(-1)
  order = jnp.argsort(labels, stable=True)
  shape = (num_mb, num_samples // num_mb)
  minibatches = jax.tree.map(lambda x: x[order].reshape(shape + x.shape[1:]), batch)

  def body(c, mb):
    return minibatch_step(cfg, nets, c, mb)

  return jax.lax.scan(body, carry, minibatches)


def env_field(state: Any, name: str) -> Any:
  """``state.info[name]`` if present, else the attribute ``state.<name>`` (the env contract's fields)."""
  info = getattr(state, "info", None) or {}
  if name in info:
    return info[name]
  if hasattr(state, name):
    return getattr(state, name)
  raise KeyError(name)


def _sampler_accepts_axis(env: Any) -> bool:
  try:
    return "axis_name" in inspect.signature(env.update_sampler).parameters
  except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
    return False


def _global_env_ids(num_local_envs: int) -> jnp.ndarray:
  """[B] global index of this device's envs (device-count independent randomness)."""
  return jax.lax.axis_index(AXIS) * num_local_envs + jnp.arange(num_local_envs)


def _per_env_keys(key: jax.Array, ids: jnp.ndarray) -> jax.Array:
  return jax.vmap(lambda i: jax.random.fold_in(key, i))(ids)


def rollout(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, env: Any, learner: LearnerState,
    state: TrainState, key: jax.Array,
) -> tuple[TrainState, Transition]:
  """Runs the policy for ``unroll_length`` steps on this device's envs; returns the [T, B] transitions."""
  params, normalizer = learner.params, learner.normalizer
  ids = _global_env_ids(state.episode_return.shape[0])
  proprio_size = nets.observation_sizes[0]

  def step(carry, t):
    env_state, ep_return, ep_length = carry
    obs = policy_lib.make_observation(env_state.obs, proprio_size)
    out = nets.apply(params, normalizer, obs)
    noise = jax.vmap(lambda k: jax.random.normal(k, (nets.action_size,)))(
        _per_env_keys(jax.random.fold_in(key, t), ids)
    )
    action = out.mean + out.std * noise
    next_state = jax.vmap(env.step)(env_state, action)
    done = next_state.done.astype(jnp.float32)
    truncation = env_field(next_state, "truncation").astype(jnp.float32) * done
    ep_return = ep_return + next_state.reward
    ep_length = ep_length + 1.0
    final_obs = policy_lib.make_observation(env_field(next_state, "final_obs"), proprio_size)
    transition = Transition(
        obs=obs, action=action, log_prob=nets.distribution.log_prob((out.mean, out.std), action),
        mean=out.mean, std=out.std, code_index=out.quantized.index,
        value=None, next_value=None,  # no leaves in the scan; filled after it
        reward=next_state.reward, termination=done * (1.0 - truncation), truncation=truncation,
        episode_return=ep_return, episode_length=ep_length, env_metrics=dict(next_state.metrics),
    )
    carry = (next_state, ep_return * (1.0 - done), ep_length * (1.0 - done))
    return carry, (transition, final_obs)

  init = (state.env_state, state.episode_return, state.episode_length)
  (env_state, ep_return, ep_length), (data, final_obs) = jax.lax.scan(
      step, init, jnp.arange(cfg.ppo.unroll_length)
  )
  # The critic does not steer the rollout: evaluating it once on all [T, B] observations after the scan
  # is the same math as per step, as two large matmul chains instead of 2 T small ones in the sequence.
  data = data._replace(
      value=nets.value_apply(params, normalizer, data.obs),
      next_value=nets.value_apply(params, normalizer, final_obs),
  )
  state = state.replace(env_state=env_state, episode_return=ep_return, episode_length=ep_length)
  return state, data


def teacher_weight(cfg: TrainConfig, iteration: jnp.ndarray) -> jnp.ndarray:
  """[] the kickstarting weight at ``iteration``: ``teacher_coef`` decayed linearly to 0."""
  fraction = 1.0 - iteration.astype(jnp.float32) / cfg.ppo.teacher_iterations
  return cfg.ppo.teacher_coef * jnp.clip(fraction, 0.0, 1.0)


def make_batch(
    cfg: TrainConfig, data: Transition, teacher: jnp.ndarray | None = None, weight: jnp.ndarray | None = None
) -> ppo_lib.PPOBatch:
  """GAE on the [T, B] rollout, flattened to [T * B] samples; ``teacher`` [T, B, A] actions and the scalar
  ``weight`` feed the optional kickstarting term."""
  targets, advantages = ppo_lib.compute_gae(
      data.reward * cfg.ppo.reward_scale, data.value, data.next_value, data.termination,
      data.truncation, cfg.ppo.gamma, cfg.ppo.gae_lambda,
  )
  flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
  return ppo_lib.PPOBatch(
      obs=jax.tree.map(flat, data.obs), action=flat(data.action), log_prob=flat(data.log_prob),
      mean=flat(data.mean), std=flat(data.std), value=flat(data.value), advantage=flat(advantages),
      target=flat(targets),
      teacher=None if teacher is None else flat(teacher),
      teacher_weight=None if teacher is None else jnp.full(flat(targets).shape, weight),
  )


def rollout_metrics(data: Transition) -> dict[str, jnp.ndarray]:
  """Episode statistics (finished episodes, over all devices) and rollout means of the env metrics."""
  done = data.termination + data.truncation
  num_done = jax.lax.psum(jnp.sum(done), AXIS)
  per_episode = lambda x: jax.lax.psum(jnp.sum(done * x), AXIS) / jnp.maximum(num_done, 1.0)  # noqa: E731
  metrics = {
      "train/episodes": num_done,
      "train/episode_return": per_episode(data.episode_return),
      "train/episode_length": per_episode(data.episode_length),
      "train/termination_fraction": per_episode(data.termination),
      "train/step_reward": jax.lax.pmean(jnp.mean(data.reward), AXIS),
  }
  for name, value in data.env_metrics.items():
    value = value.astype(jnp.float32)
    if name.startswith("episode/"):  # per-episode values, set at the step an episode ends
      metrics[name] = per_episode(value)
    else:
      metrics[name if "/" in name else f"env/{name}"] = jax.lax.pmean(jnp.mean(value), AXIS)
  return metrics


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
  env = jax.random.randint(key_env, (num_codes,), 0, cfg.ppo.num_envs) - _global_env_ids(num_local)[0]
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
  batch = make_batch(cfg, data, teacher, teacher_weight(cfg, state.iteration))

  def epoch(c, _):
    return sgd_step(cfg, nets, c, batch)

  learner, sgd_metrics = jax.lax.scan(epoch, learner, None, length=cfg.ppo.update_epochs)
  metrics = {**rollout_metrics(data), **jax.tree.map(jnp.mean, sgd_metrics)}
  if learner.normalizer is not None:
    # After the epochs, so the losses used exactly the statistics the rollout sampled with (ratio = 1).
    normalizer = running_statistics.update(learner.normalizer, data.obs, pmap_axis_name=AXIS)
    learner = learner.replace(normalizer=normalizer)
  counts = vq.code_counts(data.code_index, nets.num_codes, axis_name=AXIS)
  metrics.update(vq.codebook_metrics(counts))
  if cfg.vq.dead_code_reinit:
    learner, metrics["vq/reinit_codes"] = reinit_dead_codes(
        cfg, nets, learner, batch.obs, counts, key_reinit
    )
  env_state = state.env_state
  if hasattr(env, "update_sampler"):
    if _sampler_accepts_axis(env):
      env_state = env.update_sampler(env_state, axis_name=AXIS)
    else:
      env_state = env.update_sampler(env_state)
  state = state.replace(learner=learner, env_state=env_state, iteration=state.iteration + 1)
  return state, metrics


def init_train_state(
    cfg: TrainConfig, nets: policy_lib.VQPolicyNetworks, env: Any, key: jax.Array
) -> TrainState:
  """Fresh params, optimizer, normalizer, EMA statistics and ``num_envs`` reset envs (global batch)."""
  key_params, key_env, key_learner = jax.random.split(key, 3)
  del key
  params = nets.init(key_params)
  env_state = jax.vmap(env.reset)(_per_env_keys(key_env, jnp.arange(cfg.ppo.num_envs)))
  normalizer = None
  if cfg.ppo.normalize_observations:
    obs = policy_lib.make_observation(env_state.obs, nets.observation_sizes[0])
    single = jax.tree.map(lambda x: x[0], obs)
    normalizer = running_statistics.init_state(single)
  learner = LearnerState(
      params=params, opt_state=make_optimizer(cfg.ppo).init(params), normalizer=normalizer,
      ema=vq.init_ema_state(params["codebook"]) if cfg.vq.ema else None, key=key_learner,
  )
  zeros = jnp.zeros(cfg.ppo.num_envs)
  return TrainState(
      learner=learner, env_state=env_state, episode_return=zeros, episode_length=zeros,
      iteration=jnp.zeros((), jnp.int32),
  )


def state_specs(state: TrainState) -> TrainState:
  """PartitionSpecs of a TrainState: env state and accumulators split over ``AXIS``, the rest replicated."""
  split, replicated = (lambda _: P(AXIS)), (lambda _: P())
  return TrainState(
      learner=jax.tree.map(replicated, state.learner),
      env_state=jax.tree.map(split, state.env_state),
      episode_return=P(AXIS), episode_length=P(AXIS), iteration=P(),
  )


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


def check_env(env: Any, nets: policy_lib.VQPolicyNetworks) -> None:
  """Checks the env contract (module docstring) on ``eval_shape(env.reset)``; raises ValueError."""
  state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
  missing = []
  for name in REQUIRED_INFO:
    try:
      env_field(state, name)
    except KeyError:
      missing.append(name)
  if missing:
    raise ValueError(
        f"env {type(env).__name__}: State lacks {missing}; the loop needs 'truncation' and 'final_obs' "
        "(pre-reset observation) in State.info or as State fields, from reset() on"
    )
  adapt = lambda key: policy_lib.make_observation(env.reset(key).obs, nets.observation_sizes[0])  # noqa: E731
  sizes = tuple(int(x.shape[-1]) for x in jax.eval_shape(adapt, jax.random.PRNGKey(0)))
  if sizes != tuple(nets.observation_sizes):
    raise ValueError(
        f"env {type(env).__name__}: observation sizes (proprio, future, critic) = {sizes} but the "
        f"networks expect {tuple(nets.observation_sizes)}"
    )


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
  if devices is None:
    count = config.ppo.num_devices or jax.device_count()
    if count > jax.device_count():
      raise ValueError(f"config ppo.num_devices={count} but only {jax.device_count()} devices exist")
    devices = jax.devices()[:count]
  validate_devices(config.ppo, len(devices))
  check_env(env, nets)
  if config.ppo.teacher_coef > 0 and not hasattr(env, "teacher_action"):
    raise ValueError(f"config ppo.teacher_coef > 0 but env {type(env).__name__} has no teacher_action")
  local_envs = config.ppo.num_envs // len(devices)
  if len(devices) > 1 and devices[0].platform == "cpu" and local_envs > CPU_MAX_ENVS_PER_DEVICE:
    warnings.warn(
        f"{local_envs} envs per forced CPU device: MJX runs of 128 per device deadlocked in XLA:CPU on "
        f"2 cores (see vqloco.training.ppo_loop); <= {CPU_MAX_ENVS_PER_DEVICE} per device ran", stacklevel=2,
    )
  if len(devices) > 1 and hasattr(env, "update_sampler") and not _sampler_accepts_axis(env):
    warnings.warn(
        f"{type(env).__name__}.update_sampler takes no axis_name: on {len(devices)} devices each device's "
        "sampler only sees its own envs' episodes", stacklevel=2,
    )
  mesh = jax.sharding.Mesh(np.array(devices), (AXIS,))
  init_fn = lambda key: init_train_state(config, nets, env, key)  # noqa: E731
  specs = state_specs(jax.eval_shape(init_fn, jax.random.PRNGKey(0)))
  iteration = jax.shard_map(
      lambda s: train_step(config, nets, env, s), mesh=mesh, in_specs=(specs,),
      out_specs=(specs, P()), check_vma=False,
  )
  shardings = jax.tree.map(
      lambda s: NamedSharding(mesh, s), specs, is_leaf=lambda x: isinstance(x, P)
  )
  return Trainer(
      config=config, env=env, nets=nets, mesh=mesh,
      init=jax.jit(init_fn, out_shardings=shardings),
      # Explicit out_shardings: jit would report zero-size leaves (e.g. MJX's empty ``act``) as replicated,
      # and the changed input layout would recompile the second call.
      step=jax.jit(iteration, donate_argnums=0, out_shardings=(shardings, NamedSharding(mesh, P()))),
      iteration=iteration,
  )
