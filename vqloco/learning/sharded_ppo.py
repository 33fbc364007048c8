"""The sharded PPO core both training stages run on: rollout, GAE batches, minibatching by global env id,
gradient steps with the adaptive-KL learning rate, and the device mesh the iteration is sharded over.

A stage (vqloco.training.imitation_ppo for stage 1, vqloco.training.gait_ppo for stage 2) supplies its policy
(``observe`` / ``act`` / ``value`` to :func:`rollout`, plus an optional reward hook), its batch and loss (a
``loss_fn(params)`` for :func:`gradient_step`) and its state types; everything else is here, once.

Env contract (Brax API, single env; the core vmaps it):

* ``reset(key) -> State`` and ``step(state, action) -> State`` with ``obs``, ``reward``, ``done``
  (termination or truncation) and ``metrics`` (dict of per-env scalars, averaged over the rollout; keys
  without a ``/`` get ``env/``; ``episode/*`` keys are per-episode values set at the step an episode ends,
  averaged over those episodes).
* The env auto-resets inside ``step``. ``truncation`` is 1 where ``done`` is a time-limit / end-of-clip
  cut, and ``final_obs`` holds the observation of the true next state before the reset (equal to ``obs``
  when not done) so truncated steps bootstrap from it. Each is read from ``State.info[name]`` or, failing
  that, a ``State`` attribute of that name (a typed field); both must exist from ``reset`` on.
* Optional ``update_sampler(state[, axis_name]) -> state``: called once per iteration, after the rollout,
  on the batched (per-device) env state, so the env can turn the episodes it finished into new
  prioritized-sampling scores. With several devices it must accept ``axis_name`` and ``jax.lax.psum`` its
  tallies over it, or each device's sampler would only see its own envs (:func:`check_env_contract` warns).

Data parallelism: an iteration runs under ``jax.shard_map`` over a 1-D mesh of devices (``AXIS``). Envs are
split over devices; params, optimizer, normalizer and key are replicated and kept identical by averaging
gradients and summing statistics over ``AXIS``. Randomness per env is keyed by the *global* env index, so
the rollout does not depend on the device count; the minibatches are assigned from global env ids too
(:func:`minibatch_labels`), so a run on D devices computes the same updates as on 1 device up to float
summation order. Under ``jax.distributed`` (vqloco.distributed, ``vqloco launch``) ``jax.devices()`` lists
every process's devices, so the same mesh spans processes or hosts: each process computes its own devices'
env shards and the gradient average runs over Gloo (CPU) or NCCL (GPU) instead of inside one process.

Forced CPU devices (``XLA_FLAGS=--xla_force_host_platform_device_count=2`` plus vqloco's
``--xla_cpu_enable_concurrency_optimized_scheduler=false``), measured on the 2-core dev machine with the
MJX imitation env: 16, 64 and 128 envs (up to 64 per device) run; 256 envs (128 per device) compile and
then never finish the first iteration (0 % CPU), also with ``--xla_cpu_multi_thread_eigen=false``,
``JAX_CPU_ENABLE_ASYNC_DISPATCH=false`` or gloo collectives. The toy env of the tests runs at 256. So
keep forced-CPU-device runs at <= 64 envs per device (:func:`check_env_contract` warns above); real
accelerators are unaffected by this XLA:CPU limitation.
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
from jax.sharding import NamedSharding, PartitionSpec as P

from vqloco.configs.engine import require
from vqloco import collectives
from vqloco.learning import ppo as ppo_lib
from vqloco.networks import vq

AXIS = "devices"
REQUIRED_INFO = ("truncation", "final_obs")
CPU_MAX_ENVS_PER_DEVICE = 64  # largest per-device batch seen to run on forced CPU devices (module docstring)
LR_SCHEDULES = ("constant", "linear", "adaptive_kl")


# ---------------------------------------------------------------------------------------------- config


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """PPO settings (one iteration = ``num_envs * unroll_length`` env steps, then the updates).

  Attributes:
    num_envs: parallel envs over all devices.
    unroll_length: env steps per env per iteration.
    num_minibatches: minibatches per epoch (the batch must divide evenly, per device).
    update_epochs: passes over the batch per iteration.
    num_iterations: iterations run by ``make_train(...)(key)`` (the linear schedule decays over them).
    learning_rate: Adam step size (initial value for ``adaptive_kl``).
    lr_schedule: ``constant``, ``linear`` (to 0 at the end) or ``adaptive_kl`` (rsl_rl's rule).
    desired_kl: KL target of ``adaptive_kl``; the rate x/÷ 1.5 when KL > 2x or < x/2 of it.
    min_learning_rate, max_learning_rate: bounds of ``adaptive_kl``. rsl_rl's 1e-2 ceiling collapsed the
      codebook on the toy task of tests/training/test_ppo_loop.py (perplexity 6 -> 1.5 in 3 iterations,
      return 4.5 after 18); 3e-3 kept it healthy (perplexity ~9, return 6.0).
    gamma: discount per control step.
    gae_lambda: GAE lambda.
    clip_eps: PPO ratio clip.
    value_clip_eps: PPO2 value clip; None disables it.
    entropy_coef: entropy bonus weight.
    value_coef: value loss weight (the value loss is 0.5 * MSE).
    max_grad_norm: global gradient-norm clip.
    normalize_advantage: standardize advantages per minibatch.
    normalize_observations: brax running-statistics observation normalisation.
    reward_scale: multiplies rewards before GAE.
    num_devices: devices to split the envs over; 0 means all devices (of every process, under
      ``jax.distributed``).
    teacher_coef: kickstarting weight (beyond the paper; 0: off), decayed linearly to 0 over
      ``teacher_iterations`` (:func:`teacher_weight`); ``adaptive_kl`` holds the rate at ``learning_rate``
      meanwhile (the term moves the policy on purpose). Stage 1 pulls the policy mean toward the env's
      teacher action, stage 2 the context encoder toward the demos' stage-1 codes.
    teacher_iterations: iterations over which the kickstarting weight decays to 0.
  """

  num_envs: int = 256
  unroll_length: int = 32
  num_minibatches: int = 4
  update_epochs: int = 4
  num_iterations: int = 100
  learning_rate: float = 3e-4
  lr_schedule: str = "adaptive_kl"
  desired_kl: float = 0.01
  min_learning_rate: float = 1e-5
  max_learning_rate: float = 3e-3
  gamma: float = 0.95
  gae_lambda: float = 0.95
  clip_eps: float = 0.2
  value_clip_eps: float | None = None
  entropy_coef: float = 1e-3
  value_coef: float = 0.5
  max_grad_norm: float = 1.0
  normalize_advantage: bool = True
  normalize_observations: bool = True
  reward_scale: float = 1.0
  num_devices: int = 0
  teacher_coef: float = 0.0
  teacher_iterations: int = 50

  def __post_init__(self):
    for name in ("num_envs", "unroll_length", "num_minibatches", "update_epochs", "num_iterations"):
      require(getattr(self, name) >= 1, f"ppo.{name}", "an integer >= 1", getattr(self, name))
    require(self.num_devices >= 0, "ppo.num_devices", "an integer >= 0 (0 = all)", self.num_devices)
    for name in ("learning_rate", "desired_kl", "min_learning_rate", "max_learning_rate", "clip_eps",
                 "max_grad_norm", "reward_scale"):
      require(getattr(self, name) > 0, f"ppo.{name}", "a number > 0", getattr(self, name))
    require(self.teacher_iterations >= 1, "ppo.teacher_iterations", "an integer >= 1", self.teacher_iterations)
    for name in ("entropy_coef", "value_coef", "teacher_coef"):
      require(getattr(self, name) >= 0, f"ppo.{name}", "a number >= 0", getattr(self, name))
    for name in ("gamma", "gae_lambda"):
      require(0 <= getattr(self, name) <= 1, f"ppo.{name}", "a number in [0, 1]", getattr(self, name))
    require(self.value_clip_eps is None or self.value_clip_eps > 0, "ppo.value_clip_eps",
            "None or a number > 0", self.value_clip_eps)
    require(self.lr_schedule in LR_SCHEDULES, "ppo.lr_schedule", f"one of {LR_SCHEDULES}", self.lr_schedule)
    require(self.min_learning_rate <= self.max_learning_rate, "ppo.min_learning_rate",
            f"<= ppo.max_learning_rate ({self.max_learning_rate})", self.min_learning_rate)
    batch = self.num_envs * self.unroll_length
    require(batch % self.num_minibatches == 0, "ppo.num_minibatches",
            f"a divisor of the batch num_envs * unroll_length = {batch}", self.num_minibatches)
    if self.num_devices:
      validate_devices(self, self.num_devices)


def validate_devices(ppo: PPOConfig, num_devices: int) -> None:
  """Checks that the batch splits evenly over ``num_devices``.

  Raises:
    ValueError: when num_envs or the per-device batch does not divide.
  """
  require(ppo.num_envs % num_devices == 0, "ppo.num_envs",
          f"a multiple of the number of devices ({num_devices})", ppo.num_envs)
  local_batch = ppo.num_envs // num_devices * ppo.unroll_length
  require(local_batch % ppo.num_minibatches == 0, "ppo.num_minibatches",
          f"a divisor of the per-device batch {local_batch} (num_envs / {num_devices} devices * "
          "unroll_length)", ppo.num_minibatches)


# ------------------------------------------------------------------------------------ env and devices


def env_field(state: Any, name: str) -> Any:
  """``state.info[name]`` if present, else the attribute ``state.<name>`` (the env contract's fields)."""
  info = getattr(state, "info", None) or {}
  if name in info:
    return info[name]
  if hasattr(state, name):
    return getattr(state, name)
  raise KeyError(name)


def sampler_accepts_axis(env: Any) -> bool:
  """Whether ``env.update_sampler`` takes the ``axis_name`` keyword."""
  try:
    return "axis_name" in inspect.signature(env.update_sampler).parameters
  except (TypeError, ValueError):  # pragma: no cover - builtins without a signature
    return False


def select_devices(ppo: PPOConfig, devices: list | None = None) -> list:
  """``devices`` or the first ``ppo.num_devices`` (0: all) of ``jax.devices()``, checked against the batch.

  Raises:
    ValueError: more devices asked for than exist, or a batch that does not split over them.
  """
  if devices is None:
    count = ppo.num_devices or jax.device_count()
    if count > jax.device_count():
      raise ValueError(f"config ppo.num_devices={count} but only {jax.device_count()} devices exist")
    if jax.process_count() > 1 and count != jax.device_count():
      raise ValueError(f"config ppo.num_devices={count}: a run of {jax.process_count()} processes trains on every "
                       f"device (0 = all {jax.device_count()}), or a process would hold no env shard")
    devices = jax.devices()[:count]
  validate_devices(ppo, len(devices))
  return list(devices)


def check_env_contract(env: Any, ppo: PPOConfig, devices: list) -> None:
  """Checks the env contract (module docstring) on ``eval_shape(env.reset)``; warns about batches or sampler
  hooks that would misbehave on ``devices``.

  Raises:
    ValueError: the env's State lacks ``truncation`` or ``final_obs``.
  """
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
  local_envs = ppo.num_envs // len(devices)
  if len(devices) > 1 and devices[0].platform == "cpu" and local_envs > CPU_MAX_ENVS_PER_DEVICE:
    warnings.warn(
        f"{local_envs} envs per forced CPU device: MJX runs of 128 per device deadlocked in XLA:CPU on "
        f"2 cores (see vqloco.learning.sharded_ppo); <= {CPU_MAX_ENVS_PER_DEVICE} per device ran", stacklevel=3,
    )
  if len(devices) > 1 and hasattr(env, "update_sampler") and not sampler_accepts_axis(env):
    warnings.warn(
        f"{type(env).__name__}.update_sampler takes no axis_name: on {len(devices)} devices each device's "
        "sampler only sees its own envs' episodes", stacklevel=3,
    )


def update_env_sampler(env: Any, env_state: Any) -> Any:
  """The env's ``update_sampler`` hook on this device's batched state (summed over ``AXIS`` when it can be),
  or the state unchanged when the env has none."""
  if not hasattr(env, "update_sampler"):
    return env_state
  if sampler_accepts_axis(env):
    return env.update_sampler(env_state, axis_name=AXIS)
  return env.update_sampler(env_state)


def global_env_ids(num_local_envs: int) -> jnp.ndarray:
  """[B] global index of this device's envs (device-count independent randomness)."""
  return jax.lax.axis_index(AXIS) * num_local_envs + jnp.arange(num_local_envs)


def per_env_keys(key: jax.Array, ids: jnp.ndarray) -> jax.Array:
  """[B] keys ``fold_in(key, id)`` of the global env ids ``ids`` [B]."""
  return jax.vmap(lambda i: jax.random.fold_in(key, i))(ids)


def reset_envs(env: Any, key: jax.Array, num_envs: int) -> Any:
  """``num_envs`` reset envs (the global batch), env i from ``fold_in(key, i)``."""
  return jax.vmap(env.reset)(per_env_keys(key, jnp.arange(num_envs)))


# ------------------------------------------------------------------------------------------- rollout


class Transition(NamedTuple):
  """One rollout step for every env, stacked by the scan to [T, B, ...].

  Attributes:
    obs: the stage's network observation (its ``observe`` of the env's ``obs``).
    policy: what the stage's ``act`` recorded (a NamedTuple of [B, ...] arrays: the action, its log-prob and
      the behaviour distribution's parameters).
    value, next_value: [B] V(s_t) and V(true s_{t+1}); None inside the rollout scan, filled after it.
    reward: [B] the learner's reward (the env's, or the stage's reward hook's).
    reward_extras: per-step [B] arrays the reward hook recorded (e.g. stage 2's unscaled r_g).
    termination, truncation: [B] episode ends (disjoint).
    episode_return, episode_length: [B] of the episode ending here (valid where done).
    env_metrics: name -> [B], the env's ``State.metrics``.
  """

  obs: Any
  policy: Any
  value: jnp.ndarray | None
  next_value: jnp.ndarray | None
  reward: jnp.ndarray
  reward_extras: dict
  termination: jnp.ndarray
  truncation: jnp.ndarray
  episode_return: jnp.ndarray
  episode_length: jnp.ndarray
  env_metrics: dict


Observe = Callable[[Any], Any]
Act = Callable[[Any, jax.Array], tuple[jnp.ndarray, Any]]
RewardHook = Callable[[Any, jnp.ndarray, Any], tuple[jnp.ndarray, dict]]


def rollout(
    ppo: PPOConfig, env: Any, state: Any, key: jax.Array, *, observe: Observe, act: Act,
    value: Callable[[Any], jnp.ndarray], reward_hook: RewardHook | None = None,
) -> tuple[Any, Transition]:
  """Runs a policy for ``unroll_length`` steps on this device's envs; returns the [T, B] transitions.

  Args:
    ppo: the PPO settings (``unroll_length``).
    env: the Brax-API env (single instance; vmapped here).
    state: the stage's training state; its ``env_state``, ``episode_return`` and ``episode_length`` [B] are
      read and replaced.
    key: the rollout's key; env i at step t samples from ``fold_in(fold_in(key, t), global id of i)``.
    observe: env ``obs`` [B, ...] -> the network observation.
    act: (observation, per-env keys [B]) -> (action [B, A] for the env, the record kept in
      ``Transition.policy``).
    value: observation [T, B, ...] -> V [T, B]; evaluated once on the whole rollout after the scan.
    reward_hook: (observation, action, next env state) -> (reward [B], extras) replacing the env's reward.
  """
  ids = global_env_ids(state.episode_return.shape[0])

  def step(carry, t):
    env_state, ep_return, ep_length = carry
    obs = observe(env_state.obs)
    action, record = act(obs, per_env_keys(jax.random.fold_in(key, t), ids))
    next_state = jax.vmap(env.step)(env_state, action)
    reward, extras = next_state.reward, {}
    if reward_hook is not None:
      reward, extras = reward_hook(obs, action, next_state)
    done = next_state.done.astype(jnp.float32)
    truncation = env_field(next_state, "truncation").astype(jnp.float32) * done
    ep_return = ep_return + reward
    ep_length = ep_length + 1.0
    final_obs = observe(env_field(next_state, "final_obs"))
    transition = Transition(
        obs=obs, policy=record, value=None, next_value=None,  # no leaves in the scan; filled after it
        reward=reward, reward_extras=extras, termination=done * (1.0 - truncation), truncation=truncation,
        episode_return=ep_return, episode_length=ep_length, env_metrics=dict(next_state.metrics),
    )
    carry = (next_state, ep_return * (1.0 - done), ep_length * (1.0 - done))
    return carry, (transition, final_obs)

  init = (state.env_state, state.episode_return, state.episode_length)
  (env_state, ep_return, ep_length), (data, final_obs) = jax.lax.scan(step, init, jnp.arange(ppo.unroll_length))
  # The critic does not steer the rollout: evaluating it once on all [T, B] observations after the scan
  # is the same math as per step, as two large matmul chains instead of 2 T small ones in the sequence.
  data = data._replace(value=value(data.obs), next_value=value(final_obs))
  state = state.replace(env_state=env_state, episode_return=ep_return, episode_length=ep_length)
  return state, data


def rollout_metrics(data: Transition) -> dict[str, jnp.ndarray]:
  """Episode statistics (finished episodes, over all devices) and rollout means of the env metrics."""
  done = data.termination + data.truncation
  episode_sums = {"train/episode_return": data.episode_return, "train/episode_length": data.episode_length,
                  "train/termination_fraction": data.termination}
  step_means = {"train/step_reward": data.reward}
  for name, value in data.env_metrics.items():
    value = value.astype(jnp.float32)
    if name.startswith("episode/"):  # per-episode values, set at the step an episode ends
      episode_sums[name] = value
    else:
      step_means[name if "/" in name else f"env/{name}"] = value
  # One all-reduce for every statistic: sums over finished episodes, and step means (summed, / devices).
  local = ({k: jnp.sum(done * v) for k, v in episode_sums.items()}, {k: jnp.mean(v) for k, v in step_means.items()},
           jnp.sum(done))
  sums, means, num_done = collectives.psum(local, AXIS)
  devices = jax.lax.psum(1, AXIS)
  metrics = {"train/episodes": num_done, **{k: v / jnp.maximum(num_done, 1.0) for k, v in sums.items()},
             **{k: v / devices for k, v in means.items()}}
  return metrics


def code_metrics(code_index: jnp.ndarray, num_codes: int) -> dict[str, jnp.ndarray]:
  """``vq/*`` usage statistics of the codes a rollout chose (index [T, B], counted over all devices)."""
  return vq.codebook_metrics(vq.code_counts(code_index, num_codes, axis_name=AXIS))


# ------------------------------------------------------------------------------------------- batches


def flatten_time(x: jnp.ndarray) -> jnp.ndarray:
  """[T, B, ...] -> [T * B, ...]."""
  return x.reshape((-1,) + x.shape[2:])


def compute_advantages(ppo: PPOConfig, data: Transition) -> tuple[jnp.ndarray, jnp.ndarray]:
  """(value targets [T, B], GAE advantages [T, B]) of a rollout (rewards times ``reward_scale``)."""
  return ppo_lib.compute_gae(
      data.reward * ppo.reward_scale, data.value, data.next_value, data.termination, data.truncation,
      ppo.gamma, ppo.gae_lambda,
  )


def init_normalizer(obs: Any) -> Any:
  """Empty brax running statistics over one env's observation (``obs`` batched [B, ...])."""
  return running_statistics.init_state(jax.tree.map(lambda x: x[0], obs))


def update_normalizer(learner: Any, obs: Any) -> Any:
  """``learner`` with its observation statistics updated by the rollout's ``obs`` (summed over devices);
  unchanged without a normaliser. Run after the epochs, so the losses use exactly the statistics the rollout
  sampled with (ratio = 1)."""
  if learner.normalizer is None:
    return learner
  return learner.replace(normalizer=running_statistics.update(learner.normalizer, obs, pmap_axis_name=AXIS))


def teacher_weight(ppo: PPOConfig, iteration: jnp.ndarray) -> jnp.ndarray:
  """[] the kickstarting weight at ``iteration``: ``teacher_coef`` decayed linearly to 0."""
  fraction = 1.0 - iteration.astype(jnp.float32) / ppo.teacher_iterations
  return ppo.teacher_coef * jnp.clip(fraction, 0.0, 1.0)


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


# -------------------------------------------------------------------------------------------- updates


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


def gradient_step(
    ppo: PPOConfig, loss_fn: Callable[[Any], tuple[jnp.ndarray, dict]], learner: Any,
    hold_rate: jnp.ndarray | None = None,
) -> tuple[Any, dict[str, jnp.ndarray]]:
  """One Adam step of ``learner.params`` on ``loss_fn(params) -> (loss, metrics)`` (a per-device minibatch);
  gradients and metrics are averaged over devices. Under ``adaptive_kl`` the rate follows the minibatch's
  ``train/kl`` metric, except where ``hold_rate`` (bool []) is true: kickstarting moves the policy on
  purpose, so the rate stays at ``learning_rate`` until it ends."""
  grads, metrics = jax.grad(loss_fn, has_aux=True)(learner.params)
  grads, metrics = collectives.pmean((grads, metrics), AXIS)  # one all-reduce, not one per leaf
  opt_state = learner.opt_state
  if ppo.lr_schedule == "adaptive_kl":
    lr = adapt_learning_rate(ppo, opt_state.hyperparams["learning_rate"], metrics["train/kl"])
    if hold_rate is not None:
      lr = jnp.where(hold_rate, ppo.learning_rate, lr)
    opt_state = opt_state._replace(hyperparams={**opt_state.hyperparams, "learning_rate": lr})
  updates, opt_state = make_optimizer(ppo).update(grads, opt_state, learner.params)
  metrics = {**metrics, "train/learning_rate": opt_state.hyperparams["learning_rate"],
             "train/grad_norm": optax.tree.norm(grads)}
  return learner.replace(params=optax.apply_updates(learner.params, updates), opt_state=opt_state), metrics


def sgd_epoch(
    ppo: PPOConfig, learner: Any, batch: Any, step: Callable[[Any, Any], tuple[Any, dict]],
    side_inputs: Callable[[jax.Array, tuple[int, int]], Any] | None = None,
) -> tuple[Any, dict[str, jnp.ndarray]]:
  """One epoch: the per-device batch [T * B] (a pytree with an ``advantage`` field) split into
  ``num_minibatches`` by :func:`minibatch_labels` (device-count independent) and scanned with
  ``step(learner, minibatch)``; ``side_inputs(key, (M, N / M))`` adds a per-minibatch input scanned alongside
  (``step(learner, (minibatch, side))``). ``learner.key`` is split for the shuffle and advanced."""
  key_perm, key_next = jax.random.split(learner.key)
  learner = learner.replace(key=key_next)
  unroll, num_mb = ppo.unroll_length, ppo.num_minibatches
  num_samples = batch.advantage.shape[0]
  env_ids = global_env_ids(num_samples // unroll)
  labels = minibatch_labels(key_perm, env_ids, unroll, num_mb).reshape(-1)
  order = jnp.argsort(labels, stable=True)
  shape = (num_mb, num_samples // num_mb)
  minibatches = jax.tree.map(lambda x: x[order].reshape(shape + x.shape[1:]), batch)
  xs = minibatches if side_inputs is None else (minibatches, side_inputs(key_perm, shape))
  return jax.lax.scan(step, learner, xs)


def run_epochs(
    ppo: PPOConfig, learner: Any, epoch: Callable[[Any], tuple[Any, dict]]
) -> tuple[Any, dict[str, jnp.ndarray]]:
  """``update_epochs`` x ``epoch(learner)``; the metrics are averaged over epochs and minibatches."""
  learner, metrics = jax.lax.scan(lambda c, _: epoch(c), learner, None, length=ppo.update_epochs)
  return learner, jax.tree.map(jnp.mean, metrics)


# ------------------------------------------------------------------------------------------- sharding


def state_specs(state: Any) -> Any:
  """PartitionSpecs of a training state (a struct dataclass with ``env_state``, ``episode_return`` and
  ``episode_length``): those split over ``AXIS``, everything else replicated."""
  replicated = jax.tree.map(lambda _: P(), state)
  return replicated.replace(env_state=jax.tree.map(lambda _: P(AXIS), state.env_state),
                            episode_return=P(AXIS), episode_length=P(AXIS))


class ShardedFunctions(NamedTuple):
  """An iteration sharded over a device mesh.

  Attributes:
    mesh: the 1-D device mesh (``AXIS``).
    init: jitted key -> state, already laid out over the mesh.
    step: jitted (state, *replicated inputs) -> (state, metrics); donates the state.
    iteration: the un-jitted sharded iteration (compose it under your own jit/scan).
  """

  mesh: jax.sharding.Mesh
  init: Callable[[jax.Array], Any]
  step: Callable[..., tuple[Any, dict]]
  iteration: Callable[..., tuple[Any, dict]]


def shard_iteration(
    init_fn: Callable[[jax.Array], Any], iteration_fn: Callable[..., tuple[Any, dict]], devices: list,
    num_replicated_inputs: int = 0,
) -> ShardedFunctions:
  """Lays ``init_fn(key) -> state`` and ``iteration_fn(state, *inputs) -> (state, metrics)`` (written for
  one device's shard, :func:`state_specs`) over a mesh of ``devices``; the extra inputs are replicated."""
  mesh = jax.sharding.Mesh(np.array(devices), (AXIS,))
  specs = state_specs(jax.eval_shape(init_fn, jax.random.PRNGKey(0)))
  iteration = jax.shard_map(
      iteration_fn, mesh=mesh, in_specs=(specs,) + (P(),) * num_replicated_inputs, out_specs=(specs, P()),
      check_vma=False,
  )
  shardings = jax.tree.map(lambda s: NamedSharding(mesh, s), specs, is_leaf=lambda x: isinstance(x, P))
  return ShardedFunctions(
      mesh=mesh, init=jax.jit(init_fn, out_shardings=shardings),
      # Explicit out_shardings: jit would report zero-size leaves (e.g. MJX's empty ``act``) as replicated,
      # and the changed input layout would recompile the second call.
      step=jax.jit(iteration, donate_argnums=0, out_shardings=(shardings, NamedSharding(mesh, P()))),
      iteration=iteration,
  )
