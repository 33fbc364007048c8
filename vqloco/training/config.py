"""Stage-1 training configuration: frozen dataclasses built from dicts or ``key=value`` overrides, validated on
creation (the engine is vqloco.configs.engine; the PPO section is the sharded core's, vqloco.learning.sharded_ppo).

    cfg = TrainConfig.from_dict({"ppo": {"num_envs": 64}, "seed": 3})
    cfg = cfg.with_overrides(["num_envs=128", "vq.beta=0.5", "network.encoder_hidden=128,128"])

A key is a dotted path (``ppo.num_envs``) or, when unambiguous, a bare field name (``num_envs``). Every
error names the key and what was expected. Configs are never mutated: overrides return a new object.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from vqloco.configs.engine import (  # noqa: F401  (re-exported: the engine's names as this module had them)
    SectionedConfig, coerce_value, flatten_sections, leaf_types, parse_overrides, parse_text, read_config_file,
    require as _require, resolve_key,
)
from vqloco.learning import ppo as ppo_lib
from vqloco.learning.sharded_ppo import LR_SCHEDULES, PPOConfig, validate_devices  # noqa: F401  (re-exported)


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
  """Everything a stage-1 training run needs besides the env's own config (which holds the actuation: the
  action space is ``env.action_space``, vqloco.envs.env_config).

  Attributes:
    seed: master PRNG seed.
    checkpoint_every: iterations between checkpoints (0 disables them).
    ppo, vq, network: sections.
  """

  seed: int = 0
  checkpoint_every: int = 50
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
  vq: VQConfig = dataclasses.field(default_factory=VQConfig)
  network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)

  def __post_init__(self):
    _require(self.checkpoint_every >= 0, "checkpoint_every", "an integer >= 0", self.checkpoint_every)
    _require(self.seed >= 0, "seed", "an integer >= 0", self.seed)

  def loss_config(self) -> ppo_lib.LossConfig:
    """The loss coefficients of this config."""
    return ppo_lib.LossConfig(
        clip_eps=self.ppo.clip_eps, value_coef=self.ppo.value_coef, entropy_coef=self.ppo.entropy_coef,
        value_clip_eps=self.ppo.value_clip_eps, normalize_advantage=self.ppo.normalize_advantage,
        vq_alpha=self.vq.alpha, vq_beta=self.vq.beta, vq_codebook_term=not self.vq.ema,
    )
