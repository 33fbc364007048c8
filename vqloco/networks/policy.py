"""Stage-1 networks: trajectory encoder, codebook, Gaussian decoder and value function (paper Sec. II-A, App.).

Data flow of one step (sizes are the paper's defaults, all configurable in :func:`make_vq_policy_networks`):

    [s^p, s^f] --encoder MLP 2x256 ReLU--> z [32] --nearest code in codebook [256, 32]--> c_k
    [s^p, c_k (straight-through)] --decoder MLP 2x256 ReLU--> mean [12];  std = exp(log_std) [12]
    critic obs --value MLP--> V [scalar]

The action distribution is a plain (unbounded) diagonal Gaussian with a state-independent log-std, brax's
``NormalDistribution``. Why not tanh-squashed: the paper's action is a *change of joint velocity* (or
angle) whose useful range is set by the env's action scale; a tanh would saturate at that bound, bias
the mean of a wide Gaussian, and add a Jacobian term to every log-prob. Locomotion PPO (rsl_rl,
legged_gym, MimicKit) samples an unbounded Gaussian and the env clips the action, so the env owns the
clip and the scale (issue 4). The log-prob of the stored raw (unclipped) action stays exact.

Observation adapter (the meeting point with the env): networks consume an :class:`Observation`
``(proprio, future, critic)``. :func:`make_observation` builds it from what an env returns in
``State.obs``:

* an :class:`Observation` itself;
* a mapping with keys ``"proprio"`` (s^p) and ``"future"`` (s^f), plus either ``"critic"`` (the full
  critic input, used as is) or optionally ``"privileged"`` (critic input = [s^p, s^f, privileged]);
* a pair ``(policy_obs, critic_obs)`` with ``policy_obs`` a mapping holding ``"proprio"`` and ``"future"``;
* the brax/playground layout ``{"state": [s^p, s^f], "privileged_state": critic input}``, split at
  ``proprio_size`` (the loop passes ``nets.observation_sizes[0]``).

Params are a dict ``{"encoder", "codebook", "decoder", "log_std", "value"}``; stage 2 keeps
``codebook``, ``decoder`` and ``log_std`` frozen and replaces ``encoder``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import jax
import jax.numpy as jnp
from brax.training import distribution as brax_distribution
from brax.training.acme import running_statistics

from vqloco.networks import mlp as mlp_lib
from vqloco.networks import vq

Params = dict[str, Any]
LOG_STD_BOUNDS = (-10.0, 3.0)  # only guards exp() against overflow/underflow; never active in practice


class Observation(NamedTuple):
  """Network inputs. Leading batch axes are arbitrary ([...]).

  Attributes:
    proprio: [..., P] s^p, the robot's proprioception (126 in the paper's layout).
    future: [..., F] s^f, the reference states at 0.03, 0.06, 0.3 and 1 s ahead.
    critic: [..., C] the value function's input (may include privileged simulator state).
  """

  proprio: jnp.ndarray
  future: jnp.ndarray
  critic: jnp.ndarray


def make_observation(obs: Any, proprio_size: int | None = None) -> Observation:
  """Builds the network :class:`Observation` from an env's ``State.obs`` (see module docstring).

  Args:
    obs: the env observation, batched or not.
    proprio_size: P, needed only for the ``{"state", "privileged_state"}`` layout.

  Raises:
    ValueError: when ``obs`` has none of the accepted layouts.
  """
  if isinstance(obs, Observation):
    return obs
  if isinstance(obs, (tuple, list)) and len(obs) == 2 and isinstance(obs[0], Mapping):
    policy_obs, critic = obs
    _check_keys(policy_obs, ("proprio", "future"), "policy observation")
    return Observation(policy_obs["proprio"], policy_obs["future"], critic)
  if isinstance(obs, Mapping) and "state" in obs and "proprio" not in obs:
    _check_keys(obs, ("state", "privileged_state"), "observation")
    if proprio_size is None:
      raise ValueError("observation {'state', 'privileged_state'} needs proprio_size to split s^p from s^f")
    state = obs["state"]
    return Observation(state[..., :proprio_size], state[..., proprio_size:], obs["privileged_state"])
  if isinstance(obs, Mapping):
    _check_keys(obs, ("proprio", "future"), "observation")
    if "critic" in obs:
      critic = obs["critic"]
    else:
      parts = [obs["proprio"], obs["future"]] + ([obs["privileged"]] if "privileged" in obs else [])
      critic = jnp.concatenate(parts, axis=-1)
    return Observation(obs["proprio"], obs["future"], critic)
  raise ValueError(
      "env observation must be a vqloco Observation, a mapping with 'proprio' and 'future' (and "
      "optionally 'critic' or 'privileged'), a mapping {'state', 'privileged_state'}, or a pair "
      f"(policy mapping, critic array); got {type(obs).__name__}"
  )


def _check_keys(obs: Mapping, keys: Sequence[str], what: str) -> None:
  missing = [k for k in keys if k not in obs]
  if missing:
    raise ValueError(f"{what} is missing key(s) {missing}; it has {sorted(obs)}")


class PolicyOutput(NamedTuple):
  """The decoder's action distribution and the quantizer's result for a batch [...].

  Attributes:
    mean: [..., A] Gaussian mean.
    std: [..., A] Gaussian std (state-independent, broadcast to the batch).
    quantized: encoder output, selected code, straight-through code [..., D] and code index [...].
  """

  mean: jnp.ndarray
  std: jnp.ndarray
  quantized: vq.Quantized


@dataclasses.dataclass(frozen=True, eq=False)  # hashed by identity (holds functions)
class VQPolicyNetworks:
  """Pure functions of the stage-1 networks (the only interface losses and loops see).

  Attributes:
    init: key -> params dict.
    encode: (params, normalized Observation) -> z [..., D].
    decode: (params, normalized proprio [..., P], code [..., D]) -> (mean, std) each [..., A].
    apply: (params, normalizer | None, Observation) -> :class:`PolicyOutput` (normalizes first).
    value_apply: (params, normalizer | None, Observation) -> V [...].
    normalize: (normalizer | None, Observation) -> normalized Observation.
    distribution: brax ``NormalDistribution`` over actions; its parameters are the tuple (mean, std).
    observation_sizes: (P, F, C).
    action_size: A.
    kwargs: the factory's keyword arguments (JSON-able) to rebuild these networks from a run folder.
  """

  init: Callable[[jax.Array], Params]
  encode: Callable[[Params, Observation], jnp.ndarray]
  decode: Callable[[Params, jnp.ndarray, jnp.ndarray], tuple[jnp.ndarray, jnp.ndarray]]
  apply: Callable[[Params, Any, Observation], PolicyOutput]
  value_apply: Callable[[Params, Any, Observation], jnp.ndarray]
  normalize: Callable[[Any, Observation], Observation]
  distribution: brax_distribution.NormalDistribution
  observation_sizes: tuple[int, int, int]
  action_size: int
  kwargs: dict[str, Any]

  @property
  def num_codes(self) -> int:
    return int(self.kwargs["num_codes"])

  @property
  def latent_size(self) -> int:
    return int(self.kwargs["latent_size"])


def normalize_observation(normalizer: Any, obs: Observation) -> Observation:
  """Normalizes every field with brax running statistics; ``normalizer=None`` is the identity."""
  if normalizer is None:
    return obs
  return running_statistics.normalize(obs, normalizer)


def make_vq_policy_networks(
    proprio_size: int,
    future_size: int,
    critic_size: int,
    action_size: int,
    latent_size: int = 32,
    num_codes: int = 256,
    encoder_hidden: Sequence[int] = (256, 256),
    decoder_hidden: Sequence[int] = (256, 256),
    value_hidden: Sequence[int] = (256, 256),
    activation: str = "relu",
    init_std: float = 1.0,
    decoder_output_scale: float = 0.01,
    codebook_init_scale: float | None = None,
) -> VQPolicyNetworks:
  """Builds the stage-1 networks (defaults: the paper's appendix; the value MLP size is ours).

  Args:
    proprio_size, future_size, critic_size: P, F, C of :class:`Observation`.
    action_size: A, one per actuated joint of the robot.
    latent_size: D, the encoder output and code size.
    num_codes: K, the codebook size.
    encoder_hidden, decoder_hidden, value_hidden: hidden layer widths.
    activation: hidden activation name (vqloco.networks.mlp.ACTIVATIONS).
    init_std: initial action std (state-independent), in action units.
    decoder_output_scale: variance scale of the decoder's output kernel; small keeps initial means ~0.
    codebook_init_scale: codes start uniform in [-s, s]; None means 1/K.

  Raises:
    ValueError: for non-positive sizes or std.
  """
  kwargs = dict(
      proprio_size=proprio_size, future_size=future_size, critic_size=critic_size,
      action_size=action_size, latent_size=latent_size, num_codes=num_codes,
      encoder_hidden=list(encoder_hidden), decoder_hidden=list(decoder_hidden),
      value_hidden=list(value_hidden), activation=activation, init_std=init_std,
      decoder_output_scale=decoder_output_scale, codebook_init_scale=codebook_init_scale,
  )
  _validate_sizes(kwargs)
  act = mlp_lib.get_activation(activation)
  small = jax.nn.initializers.variance_scaling(decoder_output_scale, "fan_in", "truncated_normal")
  encoder = mlp_lib.MLP(tuple(encoder_hidden), latent_size, act)
  decoder = mlp_lib.MLP(tuple(decoder_hidden), action_size, act, output_kernel_init=small)
  value_net = mlp_lib.MLP(tuple(value_hidden), 1, act)

  def init(key: jax.Array) -> Params:
    key_enc, key_code, key_dec, key_val = jax.random.split(key, 4)
    return {
        "encoder": encoder.init(key_enc, jnp.zeros((1, proprio_size + future_size)))["params"],
        "codebook": vq.init_codebook(key_code, num_codes, latent_size, codebook_init_scale),
        "decoder": decoder.init(key_dec, jnp.zeros((1, proprio_size + latent_size)))["params"],
        "log_std": jnp.full((action_size,), jnp.log(init_std), dtype=jnp.float32),
        "value": value_net.init(key_val, jnp.zeros((1, critic_size)))["params"],
    }

  def encode(params: Params, obs: Observation) -> jnp.ndarray:
    x = jnp.concatenate([obs.proprio, obs.future], axis=-1)
    return encoder.apply({"params": params["encoder"]}, x)

  def decode(params: Params, proprio: jnp.ndarray, code: jnp.ndarray):
    mean = decoder.apply({"params": params["decoder"]}, jnp.concatenate([proprio, code], axis=-1))
    std = jnp.exp(jnp.clip(params["log_std"], *LOG_STD_BOUNDS))
    return mean, jnp.broadcast_to(std, mean.shape)

  def apply(params: Params, normalizer: Any, obs: Observation) -> PolicyOutput:
    obs = normalize_observation(normalizer, obs)
    quantized = vq.quantize(encode(params, obs), params["codebook"])
    mean, std = decode(params, obs.proprio, quantized.code_st)
    return PolicyOutput(mean=mean, std=std, quantized=quantized)

  def value_apply(params: Params, normalizer: Any, obs: Observation) -> jnp.ndarray:
    obs = normalize_observation(normalizer, obs)
    return value_net.apply({"params": params["value"]}, obs.critic)[..., 0]

  return VQPolicyNetworks(
      init=init, encode=encode, decode=decode, apply=apply, value_apply=value_apply,
      normalize=normalize_observation,
      distribution=brax_distribution.NormalDistribution(event_size=action_size),
      observation_sizes=(proprio_size, future_size, critic_size), action_size=action_size,
      kwargs=kwargs,
  )


def _validate_sizes(kwargs: dict[str, Any]) -> None:
  for name in ("proprio_size", "future_size", "critic_size", "action_size", "latent_size", "num_codes"):
    if int(kwargs[name]) < 1:
      raise ValueError(f"make_vq_policy_networks: {name} must be >= 1, got {kwargs[name]}")
  for name in ("encoder_hidden", "decoder_hidden", "value_hidden"):
    if any(int(w) < 1 for w in kwargs[name]):
      raise ValueError(f"make_vq_policy_networks: {name} widths must be >= 1, got {kwargs[name]}")
  if not kwargs["init_std"] > 0:
    raise ValueError(f"make_vq_policy_networks: init_std must be > 0, got {kwargs['init_std']}")


class ActionSample(NamedTuple):
  """One sampled action and what PPO needs to re-evaluate it (batch [...]).

  Attributes:
    action: [..., A] the raw Gaussian sample (the env clips it).
    log_prob: [...] log-density of ``action`` under the behaviour policy.
    mean, std: [..., A] the behaviour distribution (for the KL metric and adaptive learning rate).
    code_index: [...] int32 the selected code k.
  """

  action: jnp.ndarray
  log_prob: jnp.ndarray
  mean: jnp.ndarray
  std: jnp.ndarray
  code_index: jnp.ndarray


def sample_actions(
    nets: VQPolicyNetworks, params: Params, normalizer: Any, obs: Observation, key: jax.Array,
    deterministic: bool = False,
) -> ActionSample:
  """Samples a ~ N(mean, std) (or takes the mean when ``deterministic``) for a batch of observations."""
  out = nets.apply(params, normalizer, obs)
  if deterministic:
    action = out.mean
  else:
    action = out.mean + out.std * jax.random.normal(key, out.mean.shape, out.mean.dtype)
  log_prob = nets.distribution.log_prob((out.mean, out.std), action)
  return ActionSample(action, log_prob, out.mean, out.std, out.quantized.index)


def make_inference_fn(nets: VQPolicyNetworks) -> Callable[..., Callable]:
  """brax-style ``make_policy((normalizer, params), deterministic) -> policy(obs, key) -> (action, extras)``.

  ``obs`` is any layout :func:`make_observation` accepts; ``extras`` holds ``log_prob`` and ``code_index``.
  """

  def make_policy(params: tuple[Any, Params], deterministic: bool = False) -> Callable:
    normalizer, net_params = params

    def policy(obs: Any, key: jax.Array) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
      obs = make_observation(obs, nets.observation_sizes[0])
      sample = sample_actions(nets, net_params, normalizer, obs, key, deterministic)
      return sample.action, {"log_prob": sample.log_prob, "code_index": sample.code_index}

    return policy

  return make_policy
