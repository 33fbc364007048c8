"""Stage-2 networks: the context encoder (a categorical policy over the frozen stage-1 codebook) and its value.

Data flow of one step (paper Sec. II-C; sizes are the paper's defaults):

    [s^p [126], s^c [6]] --context encoder MLP 2x256 ReLU--> logits [K]  (K = the stage-1 codebook size)
    k ~ Categorical(softmax(logits))   (deterministic: k = argmax)
    [s^p (stage-1 normalised), c_k = codebook[k] [D]] --FROZEN stage-1 decoder--> mean [12] = the action
    critic obs [179] --value MLP--> V [scalar]

The executed action is the frozen decoder's *mean*: stage 2 keeps the decoder deterministic, so the only
randomness (and the only thing PPO's ratio, entropy and KL see) is the categorical choice of the code. The
log-prob of a step is log softmax(logits)[k]; its entropy is -Σ p log p over the K codes.

The frozen stage-1 part (:class:`FrozenDecoder`: codebook, decoder, log_std and the stage-1 proprio
statistics) is an explicit argument, wrapped in ``stop_gradient``: it lives next to the trainable params in
the training state but never in the optimizer state, so no gradient or update can reach it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from flax import struct

from vqloco.networks import mlp as mlp_lib
from vqloco.networks import policy as policy_lib

Params = dict[str, Any]
FROZEN_PARAM_NAMES: tuple[str, ...] = ("codebook", "decoder", "log_std")


class GaitObservation(NamedTuple):
  """Stage-2 network inputs (leading batch axes arbitrary [...]).

  Attributes:
    proprio: [..., P] s^p (126), the stage-1 proprioception.
    context: [..., X] s^c (6): velocity and height, and their targets.
    critic: [..., C] the value function's input (179 with privileged state).
  """

  proprio: jnp.ndarray
  context: jnp.ndarray
  critic: jnp.ndarray


def make_gait_observation(obs: Any) -> GaitObservation:
  """A :class:`GaitObservation` from the gait env's ``{"state", "context", "privileged_state"}`` obs.

  Raises:
    ValueError: a mapping without those keys.
  """
  if isinstance(obs, GaitObservation):
    return obs
  keys = ("state", "context", "privileged_state")
  if not hasattr(obs, "keys") or any(k not in obs for k in keys):
    have = sorted(obs) if hasattr(obs, "keys") else type(obs).__name__
    raise ValueError(f"gait observation must be a mapping with keys {list(keys)}; got {have}")
  return GaitObservation(obs["state"], obs["context"], obs["privileged_state"])


@struct.dataclass
class FrozenDecoder:
  """The frozen stage-1 pieces the context policy decodes through (constants of stage 2).

  Attributes:
    params: ``{"codebook" [K, D], "decoder", "log_std" [A]}`` of the stage-1 run.
    proprio_mean, proprio_std: [P] the stage-1 normaliser's s^p statistics (0 and 1 without one).
  """

  params: Params
  proprio_mean: jnp.ndarray
  proprio_std: jnp.ndarray


def make_frozen_decoder(stage1_params: Params, stage1_normalizer: Any, proprio_size: int) -> FrozenDecoder:
  """The :class:`FrozenDecoder` of stage-1 ``params`` and normaliser (None: identity statistics)."""
  params = {name: stage1_params[name] for name in FROZEN_PARAM_NAMES}
  if stage1_normalizer is None:
    mean, std = jnp.zeros(proprio_size), jnp.ones(proprio_size)
  else:
    mean, std = stage1_normalizer.mean.proprio, stage1_normalizer.std.proprio
  return FrozenDecoder(params=params, proprio_mean=jnp.asarray(mean), proprio_std=jnp.asarray(std))


def categorical_log_prob(logits: jnp.ndarray, index: jnp.ndarray) -> jnp.ndarray:
  """log p(index) [...] under softmax(logits); logits [..., K], index [...] int."""
  log_p = jax.nn.log_softmax(logits, axis=-1)
  return jnp.take_along_axis(log_p, index[..., None].astype(jnp.int32), axis=-1)[..., 0]


def categorical_entropy(logits: jnp.ndarray) -> jnp.ndarray:
  """-Σ_k p_k log p_k [...] nats of softmax(logits [..., K])."""
  log_p = jax.nn.log_softmax(logits, axis=-1)
  return -jnp.sum(jnp.exp(log_p) * log_p, axis=-1)


def categorical_kl(old_logits: jnp.ndarray, logits: jnp.ndarray) -> jnp.ndarray:
  """KL(old || new) [...] nats of two categoricals given by logits [..., K]."""
  old_log_p = jax.nn.log_softmax(old_logits, axis=-1)
  return jnp.sum(jnp.exp(old_log_p) * (old_log_p - jax.nn.log_softmax(logits, axis=-1)), axis=-1)


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity (holds functions)
class ContextPolicyNetworks:
  """Pure functions of the stage-2 networks.

  Attributes:
    init: key -> params ``{"encoder", "value"}`` (the trainable part only).
    logits: (params, normalizer | None, GaitObservation) -> [..., K] code logits (normalizes first).
    value_apply: (params, normalizer | None, GaitObservation) -> V [...].
    decode: (frozen, proprio [..., P] raw s^p, index [...] int) -> action mean [..., A] (no gradient).
    stage1: the stage-1 networks whose decoder is used.
    observation_sizes: (P, X, C).
    num_codes: K.
    action_size: A.
    kwargs: the factory's JSON-able keyword arguments (without ``stage1``).
  """

  init: Callable[[jax.Array], Params]
  logits: Callable[[Params, Any, GaitObservation], jnp.ndarray]
  value_apply: Callable[[Params, Any, GaitObservation], jnp.ndarray]
  decode: Callable[[FrozenDecoder, jnp.ndarray, jnp.ndarray], jnp.ndarray]
  stage1: policy_lib.VQPolicyNetworks
  observation_sizes: tuple[int, int, int]
  num_codes: int
  action_size: int
  kwargs: dict[str, Any]


def normalize_gait_observation(normalizer: Any, obs: GaitObservation) -> GaitObservation:
  """Brax running-statistics normalisation of every field; ``None`` is the identity."""
  return obs if normalizer is None else running_statistics.normalize(obs, normalizer)


def make_context_networks(
    stage1: policy_lib.VQPolicyNetworks,
    context_size: int,
    critic_size: int,
    encoder_hidden: Sequence[int] = (256, 256),
    value_hidden: Sequence[int] = (256, 256),
    activation: str = "relu",
    logits_init_scale: float = 0.01,
) -> ContextPolicyNetworks:
  """Builds the stage-2 networks on top of the stage-1 ``stage1`` networks (K, P, A come from them).

  Args:
    stage1: the stage-1 networks (their decoder and codebook size).
    context_size: X, the size of s^c.
    critic_size: C, the value function's input size.
    encoder_hidden, value_hidden: hidden widths (the paper: 2x256 ReLU).
    activation: hidden activation (vqloco.networks.mlp.ACTIVATIONS).
    logits_init_scale: variance scale of the logits layer; small starts near uniform over the codes.

  Raises:
    ValueError: non-positive sizes or scale.
  """
  proprio_size = stage1.observation_sizes[0]
  kwargs = dict(context_size=context_size, critic_size=critic_size, encoder_hidden=list(encoder_hidden),
                value_hidden=list(value_hidden), activation=activation, logits_init_scale=logits_init_scale)
  sizes = [context_size, critic_size, *encoder_hidden, *value_hidden]
  if any(int(s) < 1 for s in sizes) or not logits_init_scale > 0:
    raise ValueError(f"make_context_networks: sizes must be >= 1 and logits_init_scale > 0, got {kwargs}")
  act = mlp_lib.get_activation(activation)
  small = jax.nn.initializers.variance_scaling(logits_init_scale, "fan_in", "truncated_normal")
  encoder = mlp_lib.MLP(tuple(encoder_hidden), stage1.num_codes, act, output_kernel_init=small)
  value_net = mlp_lib.MLP(tuple(value_hidden), 1, act)

  def init(key: jax.Array) -> Params:
    key_enc, key_val = jax.random.split(key)
    return {
        "encoder": encoder.init(key_enc, jnp.zeros((1, proprio_size + context_size)))["params"],
        "value": value_net.init(key_val, jnp.zeros((1, critic_size)))["params"],
    }

  def logits(params: Params, normalizer: Any, obs: GaitObservation) -> jnp.ndarray:
    obs = normalize_gait_observation(normalizer, obs)
    x = jnp.concatenate([obs.proprio, obs.context], axis=-1)
    return encoder.apply({"params": params["encoder"]}, x)

  def value_apply(params: Params, normalizer: Any, obs: GaitObservation) -> jnp.ndarray:
    obs = normalize_gait_observation(normalizer, obs)
    return value_net.apply({"params": params["value"]}, obs.critic)[..., 0]

  def decode(frozen: FrozenDecoder, proprio: jnp.ndarray, index: jnp.ndarray) -> jnp.ndarray:
    frozen = jax.lax.stop_gradient(frozen)
    code = frozen.params["codebook"][index]
    mean, _ = stage1.decode(frozen.params, (proprio - frozen.proprio_mean) / frozen.proprio_std, code)
    return mean

  return ContextPolicyNetworks(
      init=init, logits=logits, value_apply=value_apply, decode=decode, stage1=stage1,
      observation_sizes=(proprio_size, context_size, critic_size), num_codes=stage1.num_codes,
      action_size=stage1.action_size, kwargs=kwargs,
  )


class CodeSample(NamedTuple):
  """One sampled code per env and the action it decodes to (batch [...]).

  Attributes:
    index: [...] int32 chosen code k.
    log_prob: [...] log p(k) under the behaviour policy.
    logits: [..., K] the behaviour logits (for the KL of the adaptive learning rate).
    action: [..., A] the frozen decoder's mean action of code k.
  """

  index: jnp.ndarray
  log_prob: jnp.ndarray
  logits: jnp.ndarray
  action: jnp.ndarray


def sample_codes(
    nets: ContextPolicyNetworks, params: Params, normalizer: Any, frozen: FrozenDecoder, obs: GaitObservation,
    key: jax.Array, deterministic: bool = False,
) -> CodeSample:
  """Samples k ~ Categorical(logits) (argmax when ``deterministic``) and decodes its action."""
  logits = nets.logits(params, normalizer, obs)
  if deterministic:
    index = jnp.argmax(logits, axis=-1)
  else:
    index = jax.random.categorical(key, logits, axis=-1)
  index = index.astype(jnp.int32)
  action = nets.decode(frozen, obs.proprio, index)
  return CodeSample(index, categorical_log_prob(logits, index), logits, action)
