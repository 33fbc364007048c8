"""The pure stage-2 iteration: ``make_gait_train(config, env, nets, disc_nets, frozen) -> GaitTrainer``.

One jitted iteration (:func:`gait_train_step`, under ``jax.shard_map`` over ``AXIS`` like the stage-1 loop
vqloco.training.ppo_loop) =

1. rollout ``lax.scan`` over ``unroll_length``: the context encoder samples a code index per env, the frozen
   stage-1 decoder turns it into the action (its mean), the env steps; the reward of each step is
   r = r_c + γ r_g with r_g = -log(1 - D(s^p_t, a_t)) from the discriminator *before* this iteration's update;
2. discriminator update: the input normaliser sees this rollout's fake pairs and as many demo pairs; then
   ``amp.update_epochs`` x ``amp.num_minibatches`` Adam steps of the AMP loss (fakes of this rollout,
   reals drawn uniformly from the demos, or with equal weight per gait under ``amp.balance_gaits``);
3. GAE and ``ppo.update_epochs`` x ``ppo.num_minibatches`` PPO steps on the categorical policy (ratio, entropy
   and KL of the code choice); then the observation statistics update. With ``ppo.teacher_coef`` > 0 each
   step also kickstarts the context encoder from the demos (beyond the paper): the cross-entropy of its
   logits on demo (s^p, s^c) against the code the stage-1 encoder chose there, weighted by ``teacher_coef``
   decayed linearly to 0 over ``ppo.teacher_iterations`` (the stage-1 loop's kickstarting schedule).

The frozen decoder (:class:`~vqloco.networks.context.FrozenDecoder`) is a field of the state that nothing
writes: it is not in any optimizer state and is read through ``stop_gradient``. Demos are an argument of
the step (replicated), not a compiled-in constant.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training.acme import running_statistics
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec as P

from vqloco.learning import amp as amp_lib
from vqloco.learning import ppo as ppo_lib
from vqloco.networks import context as context_lib
from vqloco.networks import discriminator as disc_lib
from vqloco.networks import vq
from vqloco.training import ppo_loop
from vqloco.training.config import validate_devices
from vqloco.training.gait_config import GaitTrainConfig
from vqloco.training.ppo_loop import AXIS


class DemoPairs(NamedTuple):
  """Real (s^p, a) pairs of the stage-1 tracker: proprio [N, P], action [N, A], and optionally the
  cumulative sampling distribution ``cdf`` [N] of the real draws (None: uniform over the pairs; see
  :func:`demo_sampling_cdf`) and, for kickstarting, each pair's stage-1 ``code`` [N] int32 and s^c
  ``context`` [N, X] (vqloco.training.demos), and the kickstarting draws' own cumulative distribution
  ``code_cdf`` [N] (None: drawn as the real pairs)."""

  proprio: jnp.ndarray
  action: jnp.ndarray
  cdf: jnp.ndarray | None = None
  code: jnp.ndarray | None = None
  context: jnp.ndarray | None = None
  code_cdf: jnp.ndarray | None = None


def demo_sampling_cdf(gait: np.ndarray, balance_gaits: bool, include: np.ndarray | None = None) -> np.ndarray | None:
  """[N] cumulative draw probabilities of the demo pairs with gait labels ``gait`` [N]: every gait present
  gets the same total probability (uniform within a gait); None (uniform over pairs) when not balancing and
  nothing is excluded. ``include`` [N] bool leaves the pairs where it is False out of the draws."""
  gait = np.asarray(gait, np.int64)
  if include is None:
    if not balance_gaits:
      return None
    include = np.ones(gait.shape, bool)
  include = np.asarray(include, bool)
  if not include.any():
    raise ValueError("demo_sampling_cdf: every demo pair is excluded")
  counts = np.bincount(gait[include], minlength=int(gait.max()) + 1)
  weights = np.where(include, 1.0 / np.maximum(counts[gait], 1) if balance_gaits else 1.0, 0.0)
  cdf = np.cumsum(weights)
  return (cdf / cdf[-1]).astype(np.float32)


def sample_demo_indices(demos: DemoPairs, key: jax.Array, shape: tuple[int, ...]) -> jnp.ndarray:
  """Indices ``shape`` of real pairs drawn from ``demos`` (uniformly, or by ``demos.cdf``)."""
  n = demos.proprio.shape[0]
  if demos.cdf is None:
    return jax.random.randint(key, shape, 0, n)
  index = jnp.searchsorted(demos.cdf, jax.random.uniform(key, shape), side="right")
  return jnp.minimum(index, n - 1)


class GaitTransition(NamedTuple):
  """One rollout step for every env, stacked to [T, B, ...] (field names as ppo_loop.Transition's)."""

  obs: context_lib.GaitObservation
  code_index: jnp.ndarray  # [B] int32
  log_prob: jnp.ndarray  # [B]
  logits: jnp.ndarray  # [B, K]
  action: jnp.ndarray  # [B, A] decoded (executed) action
  value: jnp.ndarray | None  # [B]; None inside the rollout scan, filled after it
  next_value: jnp.ndarray | None  # [B]; likewise
  reward: jnp.ndarray  # [B] r_c + γ r_g
  adversarial_reward: jnp.ndarray  # [B] r_g (unscaled)
  termination: jnp.ndarray
  truncation: jnp.ndarray
  episode_return: jnp.ndarray
  episode_length: jnp.ndarray
  env_metrics: dict


class KickstartBatch(NamedTuple):
  """Demo samples [M] for the kickstarting term: s^p, s^c, the stage-1 code, and the term's weight []."""

  proprio: jnp.ndarray
  context: jnp.ndarray
  code: jnp.ndarray
  weight: jnp.ndarray


def compute_kickstart_loss(
    params: dict, normalizer: Any, batch: KickstartBatch, *, nets: context_lib.ContextPolicyNetworks
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """(weight * mean cross-entropy of the context encoder's logits against the stage-1 codes, metrics)."""
  critic = jnp.zeros(batch.proprio.shape[:-1] + (nets.observation_sizes[2],), batch.proprio.dtype)
  logits = nets.logits(params, normalizer, context_lib.GaitObservation(batch.proprio, batch.context, critic))
  cross_entropy = -jnp.mean(context_lib.categorical_log_prob(logits, batch.code))
  accuracy = jnp.mean((jnp.argmax(logits, axis=-1) == batch.code).astype(jnp.float32))
  return batch.weight * cross_entropy, {"train/teacher_loss": cross_entropy, "train/teacher_weight": batch.weight,
                                        "train/teacher_accuracy": accuracy}


class GaitBatch(NamedTuple):
  """Flat PPO samples [N]: obs, code index, behaviour log-prob and logits [N, K], value, advantage, target."""

  obs: context_lib.GaitObservation
  code_index: jnp.ndarray
  log_prob: jnp.ndarray
  logits: jnp.ndarray
  value: jnp.ndarray
  advantage: jnp.ndarray
  target: jnp.ndarray


@struct.dataclass
class GaitLearnerState:
  """What the PPO steps update: context encoder / value params, Adam state, observation statistics, key."""

  params: dict
  opt_state: optax.OptState
  normalizer: Any
  key: jax.Array


@struct.dataclass
class DiscriminatorState:
  """The discriminator's params, Adam state and input statistics over x = [s^p, a] (None: off)."""

  params: dict
  opt_state: optax.OptState
  normalizer: Any


@struct.dataclass
class GaitTrainState:
  """The whole stage-2 state; ``env_state`` and the episode accumulators [B] are split over devices."""

  learner: GaitLearnerState
  disc: DiscriminatorState
  frozen: context_lib.FrozenDecoder
  env_state: Any
  episode_return: jnp.ndarray
  episode_length: jnp.ndarray
  iteration: jnp.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class GaitModel:
  """What the iteration needs besides the state: config, env and both network sets."""

  config: GaitTrainConfig
  env: Any
  nets: context_lib.ContextPolicyNetworks
  disc_nets: disc_lib.DiscriminatorNetworks


def make_disc_optimizer(config: GaitTrainConfig) -> optax.GradientTransformation:
  """Adam after global-norm clipping, at ``amp.learning_rate``."""
  return optax.chain(optax.clip_by_global_norm(config.amp.max_grad_norm), optax.adam(config.amp.learning_rate))


def compute_gait_ppo_loss(
    params: dict, normalizer: Any, batch: GaitBatch, *, nets: context_lib.ContextPolicyNetworks,
    coefs: ppo_lib.LossConfig, axis_name: str | None = None, kickstart: KickstartBatch | None = None,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
  """PPO on the code choice: surrogate + value_coef * value loss - entropy_coef * categorical entropy
  (+ the kickstarting term of ``kickstart``, :func:`compute_kickstart_loss`)."""
  logits = nets.logits(params, normalizer, batch.obs)
  log_prob = context_lib.categorical_log_prob(logits, batch.code_index)
  advantages = batch.advantage
  if coefs.normalize_advantage:
    advantages = ppo_lib.normalize_advantages(advantages, axis_name)
  policy_loss, policy_metrics = ppo_lib.compute_policy_loss(log_prob, batch.log_prob, advantages, coefs.clip_eps)
  values = nets.value_apply(params, normalizer, batch.obs)
  value_loss, value_metrics = ppo_lib.compute_value_loss(values, batch.target, batch.value, coefs.value_clip_eps)
  entropy = jnp.mean(context_lib.categorical_entropy(logits))
  loss = policy_loss + coefs.value_coef * value_loss - coefs.entropy_coef * entropy
  kl = jnp.mean(context_lib.categorical_kl(batch.logits, logits))
  kick_metrics = {}
  if kickstart is not None:
    kick_loss, kick_metrics = compute_kickstart_loss(params, normalizer, kickstart, nets=nets)
    loss = loss + kick_loss
  return loss, {"train/total_loss": loss, "train/entropy": entropy, "train/kl": kl, **policy_metrics,
                **value_metrics, **kick_metrics}


def rollout(model: GaitModel, state: GaitTrainState, key: jax.Array) -> tuple[GaitTrainState, GaitTransition]:
  """``unroll_length`` steps of this device's envs with r = r_c + γ r_g; returns the [T, B] transitions."""
  nets, env, learner, disc = model.nets, model.env, state.learner, state.disc
  reward_cfg = model.config.amp.reward_config()
  ids = ppo_loop._global_env_ids(state.episode_return.shape[0])  # noqa: SLF001

  def step(carry, t):
    env_state, ep_return, ep_length = carry
    obs = context_lib.make_gait_observation(env_state.obs)
    logits = nets.logits(learner.params, learner.normalizer, obs)
    keys = ppo_loop._per_env_keys(jax.random.fold_in(key, t), ids)  # noqa: SLF001
    index = jax.vmap(jax.random.categorical)(keys, logits).astype(jnp.int32)
    action = nets.decode(state.frozen, obs.proprio, index)
    nxt = jax.vmap(env.step)(env_state, action)
    r_g = amp_lib.compute_style_reward(disc.params, disc.normalizer, obs.proprio, action,
                                       nets=model.disc_nets, config=reward_cfg)
    reward = nxt.reward + reward_cfg.scale_adversarial * r_g
    done = nxt.done.astype(jnp.float32)
    truncation = ppo_loop.env_field(nxt, "truncation").astype(jnp.float32) * done
    ep_return, ep_length = ep_return + reward, ep_length + 1.0
    final_obs = context_lib.make_gait_observation(ppo_loop.env_field(nxt, "final_obs"))
    transition = GaitTransition(
        obs=obs, code_index=index, log_prob=context_lib.categorical_log_prob(logits, index), logits=logits,
        action=action, value=None, next_value=None,  # no leaves in the scan; filled after it
        reward=reward,
        adversarial_reward=r_g, termination=done * (1.0 - truncation), truncation=truncation,
        episode_return=ep_return, episode_length=ep_length, env_metrics=dict(nxt.metrics),
    )
    return (nxt, ep_return * (1.0 - done), ep_length * (1.0 - done)), (transition, final_obs)

  init = (state.env_state, state.episode_return, state.episode_length)
  (env_state, ep_return, ep_length), (data, final_obs) = jax.lax.scan(
      step, init, jnp.arange(model.config.ppo.unroll_length)
  )
  # The critic does not steer the rollout: one batched call on all [T, B] observations (ppo_loop.rollout).
  data = data._replace(value=nets.value_apply(learner.params, learner.normalizer, data.obs),
                       next_value=nets.value_apply(learner.params, learner.normalizer, final_obs))
  return state.replace(env_state=env_state, episode_return=ep_return, episode_length=ep_length), data


def _disc_minibatch(
    model: GaitModel, disc: DiscriminatorState, batch: amp_lib.DiscriminatorBatch
) -> tuple[DiscriminatorState, dict[str, jnp.ndarray]]:
  grad_fn = jax.grad(amp_lib.compute_discriminator_loss, has_aux=True)
  grads, metrics = grad_fn(disc.params, disc.normalizer, batch, nets=model.disc_nets,
                           config=model.config.amp.loss_config())
  grads, metrics = jax.lax.pmean((grads, metrics), AXIS)
  updates, opt_state = make_disc_optimizer(model.config).update(grads, disc.opt_state, disc.params)
  return disc.replace(params=optax.apply_updates(disc.params, updates), opt_state=opt_state), metrics


def update_discriminator(
    model: GaitModel, disc: DiscriminatorState, fake: DemoPairs, demos: DemoPairs, key: jax.Array
) -> tuple[DiscriminatorState, dict[str, jnp.ndarray]]:
  """Normaliser update, then ``update_epochs`` x ``num_minibatches`` steps; fake [N_local] pairs, demos [M]."""
  amp_cfg = model.config.amp
  num_fake = fake.proprio.shape[0]
  mb = num_fake // amp_cfg.num_minibatches
  device_key = jax.random.fold_in(key, jax.lax.axis_index(AXIS))
  key_norm, key_epochs = jax.random.split(device_key)
  if disc.normalizer is not None:
    real = sample_demo_indices(demos, key_norm, (num_fake,))
    x = jnp.concatenate([model.disc_nets.make_inputs(None, fake.proprio, fake.action),
                         model.disc_nets.make_inputs(None, demos.proprio[real], demos.action[real])])
    disc = disc.replace(normalizer=running_statistics.update(disc.normalizer, x, pmap_axis_name=AXIS))

  def epoch(d, k):
    key_perm, key_real = jax.random.split(k)
    order = jax.random.permutation(key_perm, num_fake)[: mb * amp_cfg.num_minibatches]
    real = sample_demo_indices(demos, key_real, (amp_cfg.num_minibatches, mb))
    shaped = jax.tree.map(lambda a: a[order].reshape((amp_cfg.num_minibatches, mb) + a.shape[1:]), fake)
    batches = amp_lib.DiscriminatorBatch(demos.proprio[real], demos.action[real], shaped.proprio, shaped.action)
    return jax.lax.scan(lambda c, b: _disc_minibatch(model, c, b), d, batches)

  disc, metrics = jax.lax.scan(epoch, disc, jax.random.split(key_epochs, amp_cfg.update_epochs))
  return disc, jax.tree.map(jnp.mean, metrics)


def make_batch(config: GaitTrainConfig, data: GaitTransition) -> GaitBatch:
  """GAE on the [T, B] rollout, flattened to [T * B]."""
  targets, advantages = ppo_lib.compute_gae(
      data.reward * config.ppo.reward_scale, data.value, data.next_value, data.termination, data.truncation,
      config.ppo.gamma, config.ppo.gae_lambda,
  )
  flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
  return GaitBatch(obs=jax.tree.map(flat, data.obs), code_index=flat(data.code_index),
                   log_prob=flat(data.log_prob), logits=flat(data.logits), value=flat(data.value),
                   advantage=flat(advantages), target=flat(targets))


def minibatch_step(
    model: GaitModel, carry: GaitLearnerState, batch: GaitBatch, kickstart: KickstartBatch | None = None
) -> tuple[GaitLearnerState, dict[str, jnp.ndarray]]:
  """One PPO gradient step on a per-device minibatch; gradients averaged over devices."""
  cfg = model.config
  grads, metrics = jax.grad(compute_gait_ppo_loss, has_aux=True)(
      carry.params, carry.normalizer, batch, nets=model.nets, coefs=cfg.loss_config(), axis_name=AXIS,
      kickstart=kickstart)
  grads, metrics = jax.lax.pmean((grads, metrics), AXIS)
  opt_state = carry.opt_state
  if cfg.ppo.lr_schedule == "adaptive_kl":
    lr = ppo_loop.adapt_learning_rate(cfg.ppo, opt_state.hyperparams["learning_rate"], metrics["train/kl"])
    if kickstart is not None:  # kickstarting moves the logits on purpose: hold the rate until it ends
      lr = jnp.where(kickstart.weight > 0, cfg.ppo.learning_rate, lr)
    opt_state = opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": lr})
  updates, opt_state = ppo_loop.make_optimizer(cfg.ppo).update(grads, opt_state, carry.params)
  metrics = {**metrics, "train/learning_rate": opt_state.hyperparams["learning_rate"],
             "train/grad_norm": optax.tree.norm(grads)}
  return carry.replace(params=optax.apply_updates(carry.params, updates), opt_state=opt_state), metrics


def kickstart_minibatches(
    demos: DemoPairs, key: jax.Array, shape: tuple[int, int], weight: jnp.ndarray
) -> KickstartBatch:
  """[num_minibatches, M] demo samples (per device) for kickstarting, drawn by ``demos.code_cdf`` or, when
  None, as the discriminator's reals."""
  draws = demos if demos.code_cdf is None else demos._replace(cdf=demos.code_cdf)
  index = sample_demo_indices(draws, jax.random.fold_in(key, jax.lax.axis_index(AXIS)), shape)
  return KickstartBatch(demos.proprio[index], demos.context[index], demos.code[index],
                        jnp.full(shape[:1], weight))


def sgd_step(
    model: GaitModel, carry: GaitLearnerState, batch: GaitBatch, demos: DemoPairs | None = None,
    kickstart_weight: jnp.ndarray | None = None,
) -> tuple[GaitLearnerState, dict[str, jnp.ndarray]]:
  """One epoch: the stage-1 loop's device-count-independent minibatch split, then scanned steps (each with
  a kickstarting batch of as many demo samples when ``kickstart_weight`` is given)."""
  key_perm, key_next = jax.random.split(carry.key)
  carry = carry.replace(key=key_next)
  unroll, num_mb = model.config.ppo.unroll_length, model.config.ppo.num_minibatches
  num_samples = batch.advantage.shape[0]
  env_ids = ppo_loop._global_env_ids(num_samples // unroll)  # noqa: SLF001
  order = jnp.argsort(ppo_loop.minibatch_labels(key_perm, env_ids, unroll, num_mb).reshape(-1), stable=True)
  shape = (num_mb, num_samples // num_mb)
  minibatches = jax.tree.map(lambda x: x[order].reshape(shape + x.shape[1:]), batch)
  if kickstart_weight is None:
    return jax.lax.scan(lambda c, mb: minibatch_step(model, c, mb), carry, minibatches)
  kick = kickstart_minibatches(demos, jax.random.fold_in(key_perm, 1), shape, kickstart_weight)
  return jax.lax.scan(lambda c, xs: minibatch_step(model, c, *xs), carry, (minibatches, kick))


def gait_train_step(
    model: GaitModel, state: GaitTrainState, demos: DemoPairs
) -> tuple[GaitTrainState, dict[str, jnp.ndarray]]:
  """One iteration on this device's shard (module docstring)."""
  key_rollout, key_disc, key_next = jax.random.split(state.learner.key, 3)
  state = state.replace(learner=state.learner.replace(key=key_next))
  state, data = rollout(model, state, key_rollout)
  flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
  fake = DemoPairs(flat(data.obs.proprio), flat(data.action))
  disc, disc_metrics = update_discriminator(model, state.disc, fake, demos, key_disc)
  batch = make_batch(model.config, data)
  weight = ppo_loop.teacher_weight(model.config, state.iteration) if model.config.ppo.teacher_coef > 0 else None
  learner, sgd_metrics = jax.lax.scan(lambda c, _: sgd_step(model, c, batch, demos, weight), state.learner,
                                      None, length=model.config.ppo.update_epochs)
  if learner.normalizer is not None:
    learner = learner.replace(normalizer=running_statistics.update(learner.normalizer, data.obs,
                                                                   pmap_axis_name=AXIS))
  metrics = {**ppo_loop.rollout_metrics(data), **jax.tree.map(jnp.mean, sgd_metrics), **disc_metrics}
  metrics["reward/adversarial"] = jax.lax.pmean(jnp.mean(data.adversarial_reward), AXIS)
  metrics.update(vq.codebook_metrics(vq.code_counts(data.code_index, model.nets.num_codes, axis_name=AXIS)))
  state = state.replace(learner=learner, disc=disc, iteration=state.iteration + 1)
  return state, metrics


def init_gait_train_state(model: GaitModel, frozen: context_lib.FrozenDecoder, key: jax.Array) -> GaitTrainState:
  """Fresh context/value params, discriminator, normalisers and ``num_envs`` reset envs."""
  cfg = model.config
  key_params, key_disc, key_env, key_learner = jax.random.split(key, 4)
  del key
  params = model.nets.init(key_params)
  env_state = jax.vmap(model.env.reset)(ppo_loop._per_env_keys(key_env, jnp.arange(cfg.ppo.num_envs)))  # noqa: SLF001
  normalizer = None
  if cfg.ppo.normalize_observations:
    obs = context_lib.make_gait_observation(env_state.obs)
    normalizer = running_statistics.init_state(jax.tree.map(lambda x: x[0], obs))
  disc_params = model.disc_nets.init(key_disc)
  disc = DiscriminatorState(
      params=disc_params, opt_state=make_disc_optimizer(cfg).init(disc_params),
      normalizer=disc_lib.init_input_normalizer(model.disc_nets) if cfg.amp.normalize_inputs else None,
  )
  learner = GaitLearnerState(params=params, opt_state=ppo_loop.make_optimizer(cfg.ppo).init(params),
                             normalizer=normalizer, key=key_learner)
  zeros = jnp.zeros(cfg.ppo.num_envs)
  return GaitTrainState(learner=learner, disc=disc, frozen=frozen, env_state=env_state, episode_return=zeros,
                        episode_length=zeros, iteration=jnp.zeros((), jnp.int32))


def _state_specs(state: GaitTrainState) -> GaitTrainState:
  split, replicated = (lambda _: P(AXIS)), (lambda _: P())
  return GaitTrainState(
      learner=jax.tree.map(replicated, state.learner), disc=jax.tree.map(replicated, state.disc),
      frozen=jax.tree.map(replicated, state.frozen), env_state=jax.tree.map(split, state.env_state),
      episode_return=P(AXIS), episode_length=P(AXIS), iteration=P(),
  )


@dataclasses.dataclass(frozen=True, eq=False)
class GaitTrainer:
  """``init(key) -> state`` and ``step(state, demos) -> (state, metrics)`` (jitted, sharded, donating)."""

  model: GaitModel
  mesh: jax.sharding.Mesh
  init: Callable[[jax.Array], GaitTrainState]
  step: Callable[[GaitTrainState, DemoPairs], tuple[GaitTrainState, dict]]


def make_gait_train(
    config: GaitTrainConfig, env: Any, nets: context_lib.ContextPolicyNetworks,
    disc_nets: disc_lib.DiscriminatorNetworks, frozen: context_lib.FrozenDecoder, devices: list | None = None,
) -> GaitTrainer:
  """Builds the jitted stage-2 functions over ``devices`` (default the first ``ppo.num_devices``, 0: all).

  Raises:
    ValueError: a batch that does not split over the devices or the discriminator minibatches.
  """
  if devices is None:
    count = config.ppo.num_devices or jax.device_count()
    if count > jax.device_count():
      raise ValueError(f"config ppo.num_devices={count} but only {jax.device_count()} devices exist")
    devices = jax.devices()[:count]
  validate_devices(config.ppo, len(devices))
  local = config.ppo.num_envs // len(devices) * config.ppo.unroll_length
  if local < config.amp.num_minibatches:
    raise ValueError(f"config amp.num_minibatches: expected <= the per-device batch {local}, got "
                     f"{config.amp.num_minibatches}")
  model = GaitModel(config=config, env=env, nets=nets, disc_nets=disc_nets)
  mesh = jax.sharding.Mesh(np.array(devices), (AXIS,))
  init_fn = lambda key: init_gait_train_state(model, frozen, key)  # noqa: E731
  specs = _state_specs(jax.eval_shape(init_fn, jax.random.PRNGKey(0)))
  iteration = jax.shard_map(lambda s, d: gait_train_step(model, s, d), mesh=mesh, in_specs=(specs, P()),
                            out_specs=(specs, P()), check_vma=False)
  shardings = jax.tree.map(lambda s: NamedSharding(mesh, s), specs, is_leaf=lambda x: isinstance(x, P))
  return GaitTrainer(
      model=model, mesh=mesh, init=jax.jit(init_fn, out_shardings=shardings),
      step=jax.jit(iteration, donate_argnums=0, out_shardings=(shardings, NamedSharding(mesh, P()))),
  )
