"""The stage-2 PPO iteration on the sharded core (vqloco.learning.sharded_ppo):
``make_gait_train(config, env, nets, disc_nets, frozen) -> GaitTrainer``.

One jitted iteration (:func:`gait_train_step`, under ``jax.shard_map`` over ``AXIS`` like stage 1's) =

1. the core's rollout: the context encoder samples a code index per env, the frozen stage-1 decoder turns it
   into the action (its mean), the env steps; the reward hook makes each step's reward r = r_c + γ r_g with
   r_g = -log(1 - D(s^p_t, a_t)) from the discriminator *before* this iteration's update;
2. discriminator update: the input normaliser sees this rollout's fake pairs and as many demo pairs; then
   ``amp.update_epochs`` x ``amp.num_minibatches`` Adam steps of the AMP loss (fakes of this rollout,
   reals drawn uniformly from the demos, or with equal weight per gait under ``amp.balance_gaits``);
3. GAE and ``ppo.update_epochs`` core epochs of the categorical policy's loss
   (vqloco.learning.context_ppo); then the observation statistics update. With ``ppo.teacher_coef`` > 0 each
   step also kickstarts the context encoder from the demos (beyond the paper): the cross-entropy of its
   logits on demo (s^p, s^c) against the code the stage-1 encoder chose there, weighted by ``teacher_coef``
   decayed linearly to 0 over ``ppo.teacher_iterations`` (the core's kickstarting schedule).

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

from vqloco.learning import amp as amp_lib
from vqloco import collectives
from vqloco.learning import sharded_ppo as core
from vqloco.learning.context_ppo import GaitBatch, KickstartBatch, compute_gait_ppo_loss
from vqloco.learning.sharded_ppo import AXIS, Transition
from vqloco.networks import context as context_lib
from vqloco.networks import discriminator as disc_lib
from vqloco.training.gait_config import GaitTrainConfig


class DemoPairs(NamedTuple):
  """Real (s^p, a) pairs of the stage-1 tracker: proprio [N, P], action [N, A], and optionally the
  cumulative sampling distribution ``cdf`` [N] of the real draws (None: uniform over the pairs; see
  :func:`demo_sampling_cdf`) and, for kickstarting, each pair's stage-1 ``code`` [N] int32 and s^c
  ``context`` [N, X] (vqloco.training.demo_pairs), and the kickstarting draws' own cumulative distribution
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


def rollout(model: GaitModel, state: GaitTrainState, key: jax.Array) -> tuple[GaitTrainState, Transition]:
  """``unroll_length`` steps of this device's envs with r = r_c + γ r_g; returns the [T, B] transitions
  (``policy``: a :class:`~vqloco.networks.context.CodeSample` per step; ``reward_extras["adversarial_reward"]``:
  the unscaled r_g)."""
  nets, learner, disc = model.nets, state.learner, state.disc
  reward_cfg = model.config.amp.reward_config()

  def act(obs, keys):
    logits = nets.logits(learner.params, learner.normalizer, obs)
    index = jax.vmap(jax.random.categorical)(keys, logits).astype(jnp.int32)
    action = nets.decode(state.frozen, obs.proprio, index)
    return action, context_lib.CodeSample(index, context_lib.categorical_log_prob(logits, index), logits, action)

  def reward_hook(obs, action, next_state):
    r_g = amp_lib.compute_style_reward(disc.params, disc.normalizer, obs.proprio, action,
                                       nets=model.disc_nets, config=reward_cfg)
    return next_state.reward + reward_cfg.scale_adversarial * r_g, {"adversarial_reward": r_g}

  return core.rollout(
      model.config.ppo, model.env, state, key, observe=context_lib.make_gait_observation, act=act,
      value=lambda obs: nets.value_apply(learner.params, learner.normalizer, obs), reward_hook=reward_hook,
  )


def _disc_minibatch(
    model: GaitModel, disc: DiscriminatorState, batch: amp_lib.DiscriminatorBatch
) -> tuple[DiscriminatorState, dict[str, jnp.ndarray]]:
  grad_fn = jax.grad(amp_lib.compute_discriminator_loss, has_aux=True)
  grads, metrics = grad_fn(disc.params, disc.normalizer, batch, nets=model.disc_nets,
                           config=model.config.amp.loss_config())
  grads, metrics = collectives.pmean((grads, metrics), AXIS)  # one all-reduce, not one per leaf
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


def make_batch(config: GaitTrainConfig, data: Transition) -> GaitBatch:
  """GAE on the [T, B] rollout, flattened to [T * B]."""
  targets, advantages = core.compute_advantages(config.ppo, data)
  flat, record = core.flatten_time, data.policy
  return GaitBatch(obs=jax.tree.map(flat, data.obs), code_index=flat(record.index),
                   log_prob=flat(record.log_prob), logits=flat(record.logits), value=flat(data.value),
                   advantage=flat(advantages), target=flat(targets))


def minibatch_step(
    model: GaitModel, carry: GaitLearnerState, batch: GaitBatch, kickstart: KickstartBatch | None = None
) -> tuple[GaitLearnerState, dict[str, jnp.ndarray]]:
  """One PPO gradient step on a per-device minibatch; gradients averaged over devices."""
  def loss(params):
    return compute_gait_ppo_loss(params, carry.normalizer, batch, nets=model.nets, coefs=model.config.loss_config(),
                                 axis_name=AXIS, kickstart=kickstart)

  return core.gradient_step(model.config.ppo, loss, carry, None if kickstart is None else kickstart.weight > 0)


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
  """One epoch: the core's device-count-independent minibatch split, then scanned steps (each with a
  kickstarting batch of as many demo samples when ``kickstart_weight`` is given)."""
  if kickstart_weight is None:
    return core.sgd_epoch(model.config.ppo, carry, batch, lambda c, mb: minibatch_step(model, c, mb))
  side = lambda key, shape: kickstart_minibatches(demos, jax.random.fold_in(key, 1), shape, kickstart_weight)  # noqa: E731
  return core.sgd_epoch(model.config.ppo, carry, batch, lambda c, xs: minibatch_step(model, c, *xs), side)


def gait_train_step(
    model: GaitModel, state: GaitTrainState, demos: DemoPairs
) -> tuple[GaitTrainState, dict[str, jnp.ndarray]]:
  """One iteration on this device's shard (module docstring)."""
  ppo = model.config.ppo
  key_rollout, key_disc, key_next = jax.random.split(state.learner.key, 3)
  state = state.replace(learner=state.learner.replace(key=key_next))
  state, data = rollout(model, state, key_rollout)
  fake = DemoPairs(core.flatten_time(data.obs.proprio), core.flatten_time(data.policy.action))
  disc, disc_metrics = update_discriminator(model, state.disc, fake, demos, key_disc)
  batch = make_batch(model.config, data)
  weight = core.teacher_weight(ppo, state.iteration) if ppo.teacher_coef > 0 else None
  learner, sgd_metrics = core.run_epochs(ppo, state.learner, lambda c: sgd_step(model, c, batch, demos, weight))
  learner = core.update_normalizer(learner, data.obs)
  metrics = {**core.rollout_metrics(data), **sgd_metrics, **disc_metrics}
  metrics["reward/adversarial"] = jax.lax.pmean(jnp.mean(data.reward_extras["adversarial_reward"]), AXIS)
  metrics.update(core.code_metrics(data.policy.index, model.nets.num_codes))
  env_state = core.update_env_sampler(model.env, state.env_state)
  state = state.replace(learner=learner, disc=disc, env_state=env_state, iteration=state.iteration + 1)
  return state, metrics


def init_gait_train_state(model: GaitModel, frozen: context_lib.FrozenDecoder, key: jax.Array) -> GaitTrainState:
  """Fresh context/value params, discriminator, normalisers and ``num_envs`` reset envs."""
  cfg = model.config
  key_params, key_disc, key_env, key_learner = jax.random.split(key, 4)
  del key
  params = model.nets.init(key_params)
  env_state = core.reset_envs(model.env, key_env, cfg.ppo.num_envs)
  normalizer = None
  if cfg.ppo.normalize_observations:
    normalizer = core.init_normalizer(context_lib.make_gait_observation(env_state.obs))
  disc_params = model.disc_nets.init(key_disc)
  disc = DiscriminatorState(
      params=disc_params, opt_state=make_disc_optimizer(cfg).init(disc_params),
      normalizer=disc_lib.init_input_normalizer(model.disc_nets) if cfg.amp.normalize_inputs else None,
  )
  learner = GaitLearnerState(params=params, opt_state=core.make_optimizer(cfg.ppo).init(params),
                             normalizer=normalizer, key=key_learner)
  zeros = jnp.zeros(cfg.ppo.num_envs)
  return GaitTrainState(learner=learner, disc=disc, frozen=frozen, env_state=env_state, episode_return=zeros,
                        episode_length=zeros, iteration=jnp.zeros((), jnp.int32))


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
    ValueError: an env that breaks the contract, or a batch that does not split over the devices or the
      discriminator minibatches.
  """
  devices = core.select_devices(config.ppo, devices)
  local = config.ppo.num_envs // len(devices) * config.ppo.unroll_length
  if local < config.amp.num_minibatches:
    raise ValueError(f"config amp.num_minibatches: expected <= the per-device batch {local}, got "
                     f"{config.amp.num_minibatches}")
  core.check_env_contract(env, config.ppo, devices)
  model = GaitModel(config=config, env=env, nets=nets, disc_nets=disc_nets)
  sharded = core.shard_iteration(lambda key: init_gait_train_state(model, frozen, key),
                                 lambda s, d: gait_train_step(model, s, d), devices, num_replicated_inputs=1)
  return GaitTrainer(model=model, mesh=sharded.mesh, init=sharded.init, step=sharded.step)
