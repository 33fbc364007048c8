"""Training configuration: frozen dataclasses built from dicts or ``key=value`` overrides, validated on creation.

    cfg = TrainConfig.from_dict({"ppo": {"num_envs": 64}, "seed": 3})
    cfg = cfg.with_overrides(["num_envs=128", "vq.beta=0.5", "network.encoder_hidden=128,128"])

A key is a dotted path (``ppo.num_envs``) or, when unambiguous, a bare field name (``num_envs``). Every
error names the key and what was expected. Configs are never mutated: overrides return a new object.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import json
import types
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping

from vqloco import robot as robot_lib
from vqloco.learning import ppo as ppo_lib

LR_SCHEDULES = ("constant", "linear", "adaptive_kl")


class SectionedConfig:
  """``from_dict`` / ``with_values`` / ``with_overrides`` / ``to_dict`` for a frozen config dataclass whose
  fields are scalars or section dataclasses (``ppo``, ``vq``, ...). Keys are dotted paths or, when
  unambiguous, bare field names; errors say ``unknown <CONFIG_NAME> key``."""

  CONFIG_NAME = "config"

  @classmethod
  def from_dict(cls, values: Mapping[str, Any]):
    """Builds a config from nested sections and/or dotted or bare keys."""
    return cls().with_values(flatten_sections(cls, values))

  def with_values(self, values: Mapping[str, Any]):
    """A copy with the given (dotted or bare) keys replaced; values are coerced to the field types."""
    types_ = leaf_types(type(self))
    sections: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, value in values.items():
      path = resolve_key(key, types_, self.CONFIG_NAME)
      coerced = coerce_value(value, types_[path], path)
      if "." in path:
        section, name = path.split(".")
        sections.setdefault(section, {})[name] = coerced
      else:
        top[path] = coerced
    for section, changes in sections.items():
      top[section] = dataclasses.replace(getattr(self, section), **changes)
    return dataclasses.replace(self, **top)

  def with_overrides(self, overrides: Iterable[str]):
    """A copy with ``["key=value", ...]`` applied; values are parsed as JSON when possible."""
    return self.with_values(parse_overrides(overrides))

  def to_dict(self) -> dict[str, Any]:
    """Nested JSON-able dict (tuples become lists); ``from_dict(to_dict())`` round-trips."""
    return json.loads(json.dumps(dataclasses.asdict(self)))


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
    num_devices: devices to split the envs over; 0 means all local devices.
    teacher_coef: kickstarting weight (beyond the paper; 0: off): the policy mean is also pulled toward the
      env's teacher action (``env.teacher_action``, e.g. PD tracking of the reference) by
      coef · mean (μ − a*)², decayed linearly to 0 over ``teacher_iterations``; ``adaptive_kl`` holds the
      rate at ``learning_rate`` meanwhile (the term moves the mean on purpose).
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
      _require(getattr(self, name) >= 1, f"ppo.{name}", "an integer >= 1", getattr(self, name))
    _require(self.num_devices >= 0, "ppo.num_devices", "an integer >= 0 (0 = all)", self.num_devices)
    for name in ("learning_rate", "desired_kl", "min_learning_rate", "max_learning_rate", "clip_eps",
                 "max_grad_norm", "reward_scale"):
      _require(getattr(self, name) > 0, f"ppo.{name}", "a number > 0", getattr(self, name))
    _require(self.teacher_iterations >= 1, "ppo.teacher_iterations", "an integer >= 1",
             self.teacher_iterations)
    for name in ("entropy_coef", "value_coef", "teacher_coef"):
      _require(getattr(self, name) >= 0, f"ppo.{name}", "a number >= 0", getattr(self, name))
    for name in ("gamma", "gae_lambda"):
      _require(0 <= getattr(self, name) <= 1, f"ppo.{name}", "a number in [0, 1]", getattr(self, name))
    _require(self.value_clip_eps is None or self.value_clip_eps > 0, "ppo.value_clip_eps",
             "None or a number > 0", self.value_clip_eps)
    _require(self.lr_schedule in LR_SCHEDULES, "ppo.lr_schedule", f"one of {LR_SCHEDULES}",
             self.lr_schedule)
    _require(self.min_learning_rate <= self.max_learning_rate, "ppo.min_learning_rate",
             f"<= ppo.max_learning_rate ({self.max_learning_rate})", self.min_learning_rate)
    batch = self.num_envs * self.unroll_length
    _require(batch % self.num_minibatches == 0, "ppo.num_minibatches",
             f"a divisor of the batch num_envs * unroll_length = {batch}", self.num_minibatches)
    if self.num_devices:
      validate_devices(self, self.num_devices)


@dataclasses.dataclass(frozen=True)
class VQConfig:
  """The VQ term (paper: alpha = 1, beta = 0.25) and optional codebook maintenance (off by default).

  Attributes:
    alpha: weight of the VQ term in the loss.
    beta: commitment weight.
    ema: update the codebook by EMA of assigned encoder outputs instead of the codebook loss.
    ema_decay: EMA decay in [0, 1).
    ema_eps: Laplace smoothing of the EMA counts.
    dead_code_reinit: once per iteration, move codes the rollout never chose onto encoder outputs.
    dead_code_threshold: a code is dead when chosen fewer times than this in an iteration's rollout.
    dead_code_noise: std of the noise added to re-initialised codes.
  """

  alpha: float = 1.0
  beta: float = 0.25
  ema: bool = False
  ema_decay: float = 0.99
  ema_eps: float = 1e-5
  dead_code_reinit: bool = False
  dead_code_threshold: float = 1.0
  dead_code_noise: float = 0.01

  def __post_init__(self):
    for name in ("alpha", "beta", "dead_code_noise"):
      _require(getattr(self, name) >= 0, f"vq.{name}", "a number >= 0", getattr(self, name))
    _require(0 <= self.ema_decay < 1, "vq.ema_decay", "a number in [0, 1)", self.ema_decay)
    _require(self.ema_eps > 0, "vq.ema_eps", "a number > 0", self.ema_eps)
    _require(self.dead_code_threshold > 0, "vq.dead_code_threshold", "a number > 0",
             self.dead_code_threshold)


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
  """Sizes of the stage-1 networks (paper appendix; the value MLP is ours). See make_vq_policy_networks."""

  latent_size: int = 32
  num_codes: int = 256
  encoder_hidden: tuple[int, ...] = (256, 256)
  decoder_hidden: tuple[int, ...] = (256, 256)
  value_hidden: tuple[int, ...] = (256, 256)
  activation: str = "relu"
  init_std: float = 1.0
  decoder_output_scale: float = 0.01
  codebook_init_scale: float | None = None

  def __post_init__(self):
    for name in ("latent_size", "num_codes"):
      _require(getattr(self, name) >= 1, f"network.{name}", "an integer >= 1", getattr(self, name))
    for name in ("encoder_hidden", "decoder_hidden", "value_hidden"):
      _require(all(w >= 1 for w in getattr(self, name)), f"network.{name}",
               "widths >= 1", getattr(self, name))
    for name in ("init_std", "decoder_output_scale"):
      _require(getattr(self, name) > 0, f"network.{name}", "a number > 0", getattr(self, name))
    _require(self.codebook_init_scale is None or self.codebook_init_scale > 0,
             "network.codebook_init_scale", "None or a number > 0", self.codebook_init_scale)

  def network_kwargs(self) -> dict[str, Any]:
    """Keyword arguments for ``vqloco.networks.make_vq_policy_networks``."""
    return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class TrainConfig(SectionedConfig):
  """Everything a stage-1 training run needs besides the env's own config.

  Attributes:
    seed: master PRNG seed.
    action_space: one of vqloco.robot.ActionSpace values (the env consumes it).
    checkpoint_every: iterations between checkpoints (0 disables them).
    ppo, vq, network: sections.
  """

  seed: int = 0
  action_space: str = robot_lib.ActionSpace.DELTA_QDOT.value
  checkpoint_every: int = 50
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
  vq: VQConfig = dataclasses.field(default_factory=VQConfig)
  network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)

  def __post_init__(self):
    spaces = tuple(s.value for s in robot_lib.ActionSpace)
    _require(self.action_space in spaces, "action_space", f"one of {spaces}", self.action_space)
    _require(self.checkpoint_every >= 0, "checkpoint_every", "an integer >= 0", self.checkpoint_every)
    _require(self.seed >= 0, "seed", "an integer >= 0", self.seed)

  def loss_config(self) -> ppo_lib.LossConfig:
    """The loss coefficients of this config."""
    return ppo_lib.LossConfig(
        clip_eps=self.ppo.clip_eps, value_coef=self.ppo.value_coef, entropy_coef=self.ppo.entropy_coef,
        value_clip_eps=self.ppo.value_clip_eps, normalize_advantage=self.ppo.normalize_advantage,
        vq_alpha=self.vq.alpha, vq_beta=self.vq.beta, vq_codebook_term=not self.vq.ema,
    )


def read_config_file(config_file: str | Path) -> dict[str, Any]:
  """The mapping of config sections in a JSON or TOML (``.toml``) file, or in a bundled config named
  ``config_file`` (vqloco.configs, e.g. ``stage1_cpu``).

  Raises:
    FileNotFoundError: no such file.
    ValueError: not valid JSON / TOML, or not an object at the top level.
  """
  from vqloco import configs  # noqa: PLC0415  (bundled config names)

  path = configs.resolve_config(config_file)
  kind = "TOML" if path.suffix == ".toml" else "JSON"
  try:
    if kind == "TOML":
      import tomllib  # noqa: PLC0415

      values = tomllib.loads(path.read_text())
    else:
      values = json.loads(path.read_text())
  except ValueError as e:  # json.JSONDecodeError, tomllib.TOMLDecodeError and UnicodeDecodeError are ValueErrors
    raise ValueError(f"config file {path}: not valid {kind}: {e}") from e
  if not isinstance(values, dict):
    raise ValueError(f"config file {path}: expected an object of config sections, got {type(values).__name__}")
  return values


def validate_devices(ppo: PPOConfig, num_devices: int) -> None:
  """Checks that the batch splits evenly over ``num_devices``.

  Raises:
    ValueError: when num_envs or the per-device batch does not divide.
  """
  _require(ppo.num_envs % num_devices == 0, "ppo.num_envs",
           f"a multiple of the number of devices ({num_devices})", ppo.num_envs)
  local_batch = ppo.num_envs // num_devices * ppo.unroll_length
  _require(local_batch % ppo.num_minibatches == 0, "ppo.num_minibatches",
           f"a divisor of the per-device batch {local_batch} (num_envs / {num_devices} devices * "
           "unroll_length)", ppo.num_minibatches)


def check_local_devices(ppo: PPOConfig) -> int:
  """The device count a run of ``ppo`` shards over (``num_devices``, 0: all local devices), checked to exist
  and to split the batch evenly (:func:`validate_devices`), so a bad config fails before a run writes.

  Raises:
    ValueError: more devices asked for than exist, or a batch that does not split.
  """
  import jax  # noqa: PLC0415  (configs are read without JAX elsewhere)

  count = ppo.num_devices or jax.device_count()
  if count > jax.device_count():
    raise ValueError(f"config ppo.num_devices={count} but only {jax.device_count()} devices exist")
  validate_devices(ppo, count)
  return count


def _require(ok: bool, key: str, expected: str, got: Any) -> None:
  if not ok:
    raise ValueError(f"config {key}: expected {expected}, got {got!r}")


def _sections(cls: type) -> dict[str, type]:
  return {name: hint for name, hint in typing.get_type_hints(cls).items() if dataclasses.is_dataclass(hint)}


def leaf_types(cls: type) -> dict[str, Any]:
  """Dotted path -> resolved type hint of every leaf field of the sectioned config class ``cls``."""
  out = {}
  for name, hint in typing.get_type_hints(cls).items():
    if dataclasses.is_dataclass(hint):
      out.update({f"{name}.{sub}": sub_hint for sub, sub_hint in typing.get_type_hints(hint).items()})
    else:
      out[name] = hint
  return out


def resolve_key(key: str, paths: Iterable[str], what: str = "config") -> str:
  """The dotted path of ``key`` (itself, or the one path ending in it).

  Raises:
    ValueError: ``unknown <what> key`` with close matches and the valid keys, or an ambiguous bare key.
  """
  paths = list(paths)
  if key in paths:
    return key
  matches = [p for p in paths if p.split(".")[-1] == key]
  if len(matches) == 1:
    return matches[0]
  if len(matches) > 1:
    raise ValueError(f"{what} key {key!r} is ambiguous: use one of {matches}")
  close = difflib.get_close_matches(key, paths + [p.split(".")[-1] for p in paths], n=3)
  hint = f"; did you mean {close}?" if close else ""
  raise ValueError(f"unknown {what} key {key!r}{hint} Valid keys: {sorted(paths)}")


def flatten_sections(cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
  """Nested ``{section: {field: value}}`` and dotted/bare keys -> one flat ``{key: value}`` dict."""
  if not isinstance(values, Mapping):
    raise ValueError(f"config root: expected a mapping, got {type(values).__name__}")
  sections, out = _sections(cls), {}
  for key, value in values.items():
    if key in sections and isinstance(value, Mapping):
      out.update({f"{key}.{sub}": v for sub, v in value.items()})
    else:
      out[key] = value
  return out


def parse_overrides(overrides: Iterable[str]) -> dict[str, Any]:
  """``["a.b=1", ...]`` -> ``{"a.b": 1}`` (values by :func:`parse_text`).

  Raises:
    ValueError: an item without ``=``.
  """
  values = {}
  for item in overrides:
    if "=" not in item:
      raise ValueError(f"override {item!r}: expected the form key=value")
    key, text = item.split("=", 1)
    values[key.strip()] = parse_text(text.strip())
  return values


def parse_text(text: str) -> Any:
  """JSON when it parses (numbers, true/false, null, lists), else the raw string."""
  try:
    return json.loads(text)
  except json.JSONDecodeError:
    lowered = text.lower()
    if lowered in ("true", "false"):
      return lowered == "true"
    if lowered in ("none", "null"):
      return None
    return text


def coerce_value(value: Any, hint: Any, key: str) -> Any:
  """Checks / converts a parsed (JSON or ``key=value``) value to the field type ``hint``: bool, int, float,
  str, enums, tuples (``"256,256"`` and a bare int are accepted for ``tuple[int, ...]``) and unions.

  Raises:
    ValueError: naming ``key`` and what was expected.
  """
  origin, args = typing.get_origin(hint), typing.get_args(hint)
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in args:
      return None
    if isinstance(value, str) and str in args:
      return value  # e.g. ActionSpace | str: the dataclass converts it
    return coerce_value(value, next(a for a in args if a is not type(None)), key)
  if origin is tuple:
    return _coerce_tuple(value, args, key)
  if isinstance(hint, type) and issubclass(hint, enum.Enum):
    try:
      return hint(value)
    except ValueError:
      raise ValueError(f"config {key}: expected one of {[m.value for m in hint]}, got {value!r}") from None
  if hint is bool:
    if isinstance(value, bool):
      return value
    raise ValueError(f"config {key}: expected true or false, got {value!r}")
  if hint is int:
    if isinstance(value, int) and not isinstance(value, bool):
      return value
    if isinstance(value, float) and value.is_integer():
      return int(value)
    raise ValueError(f"config {key}: expected an integer, got {value!r}")
  if hint is float:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
      return float(value)
    raise ValueError(f"config {key}: expected a number, got {value!r}")
  if hint is str:
    if isinstance(value, str):
      return value
    raise ValueError(f"config {key}: expected a string, got {value!r}")
  raise ValueError(f"config {key}: unsupported field type {hint}")  # pragma: no cover


def _coerce_tuple(value: Any, args: tuple, key: str) -> tuple:
  if isinstance(value, str):
    value = [parse_text(v.strip()) for v in value.replace("(", "").replace(")", "").split(",") if v.strip()]
  if isinstance(value, int) and not isinstance(value, bool):
    value = [value]
  if not isinstance(value, (list, tuple)):
    raise ValueError(f"config {key}: expected a list, got {value!r}")
  inner = args[:1] * len(value) if (len(args) == 2 and args[1] is Ellipsis) else args
  if len(inner) != len(value):
    raise ValueError(f"config {key}: expected a list of {len(inner)} values, got {value!r}")
  return tuple(coerce_value(v, t, key) for v, t in zip(value, inner))
