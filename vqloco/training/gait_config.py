"""Stage-2 (gait activation) training configuration: frozen dataclasses, ``key=value`` overrides, and the
gait env config derived from the stage-1 run.

    cfg = GaitTrainConfig.from_dict({"ppo": {"num_envs": 64}, "amp": {"scale_adversarial": 0.5}})
    cfg = cfg.with_overrides(["num_envs=32", "amp.learning_rate=1e-4", "network.encoder_hidden=128,128"])

Keys are dotted paths (``amp.learning_rate``) or, when unambiguous, bare field names, exactly like
vqloco.training.config.TrainConfig (both on the one engine, vqloco.configs.engine). Env settings (the gait env's
:class:`~vqloco.envs.gait_activation.GaitActivationEnvConfig`) are separate; ``env.`` overrides go there.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping, Sequence

from vqloco.envs import gait_activation as gait_env
from vqloco.learning import amp as amp_lib
from vqloco.motion import gaits
from vqloco.learning import ppo as ppo_lib
from vqloco.rewards import adversarial as adversarial_lib
from vqloco.configs import engine
from vqloco.learning.sharded_ppo import PPOConfig

_require = engine.require
# Fields copied from the stage-1 env config: the frozen decoder only makes sense with the same actuation.
SHARED_ENV_FIELDS: tuple[str, ...] = ("robot", "action_space", "action_scale", "action_prior_gain", "pd")


@dataclasses.dataclass(frozen=True)
class AMPConfig:
  """The adversarial part: discriminator D(s^p, a), its training and the reward r = r_c + γ r_g.

  Attributes:
    scale_adversarial: γ, the weight of r_g (the paper's 1).
    objective: ``sigmoid_ce`` (default) or ``least_squares`` (vqloco.learning.amp).
    grad_penalty: w_gp on real samples; None = the objective's default (5 / 10).
    logit_reg: weight of the squared output kernel.
    min_one_minus_d: the sigmoid-CE reward clamp 1 − D >= this.
    learning_rate: Adam step of the discriminator.
    num_minibatches: discriminator steps per epoch; the rollout's fake pairs are split into them and as many
      real pairs are drawn from the demos for each.
    update_epochs: passes of the discriminator over the rollout per iteration.
    max_grad_norm: global-norm clip of the discriminator gradient.
    hidden: hidden widths of D (the paper: 256, 256).
    normalize_inputs: running-statistics normalisation of x = [s^p, a] (real and fake).
    balance_gaits: draw real pairs with the same total probability for every gait label in the demos
      (beyond the paper: a tracker that falls early in runs and jumps records mostly standing, and the
      discriminator then pays for standing).
  """

  scale_adversarial: float = 1.0
  objective: str = adversarial_lib.DiscriminatorObjective.SIGMOID_CE.value
  grad_penalty: float | None = None
  logit_reg: float = 0.0
  min_one_minus_d: float = 1e-4
  learning_rate: float = 1e-4
  num_minibatches: int = 4
  update_epochs: int = 1
  max_grad_norm: float = 1.0
  hidden: tuple[int, ...] = (256, 256)
  normalize_inputs: bool = True
  balance_gaits: bool = False

  def __post_init__(self):
    objectives = tuple(o.value for o in adversarial_lib.DiscriminatorObjective)
    _require(self.objective in objectives, "amp.objective", f"one of {objectives}", self.objective)
    _require(self.scale_adversarial >= 0, "amp.scale_adversarial", "a number >= 0", self.scale_adversarial)
    for name in ("learning_rate", "max_grad_norm"):
      _require(getattr(self, name) > 0, f"amp.{name}", "a number > 0", getattr(self, name))
    for name in ("num_minibatches", "update_epochs"):
      _require(getattr(self, name) >= 1, f"amp.{name}", "an integer >= 1", getattr(self, name))
    _require(0 < self.min_one_minus_d < 1, "amp.min_one_minus_d", "a number in (0, 1)", self.min_one_minus_d)
    _require(self.grad_penalty is None or self.grad_penalty >= 0, "amp.grad_penalty", "None or >= 0",
             self.grad_penalty)
    _require(self.logit_reg >= 0, "amp.logit_reg", "a number >= 0", self.logit_reg)
    _require(len(self.hidden) > 0 and all(w >= 1 for w in self.hidden), "amp.hidden", "widths >= 1",
             self.hidden)

  def loss_config(self) -> amp_lib.AMPLossConfig:
    """The discriminator objective's coefficients."""
    return amp_lib.AMPLossConfig(self.objective, self.grad_penalty, self.logit_reg)

  def reward_config(self) -> adversarial_lib.AdversarialRewardConfig:
    """The adversarial reward's objective, clamp and scale γ."""
    return adversarial_lib.AdversarialRewardConfig(self.objective, self.min_one_minus_d, self.scale_adversarial)


@dataclasses.dataclass(frozen=True)
class ContextNetworkConfig:
  """Sizes of the context encoder and value MLPs (vqloco.networks.context.make_context_networks)."""

  encoder_hidden: tuple[int, ...] = (256, 256)
  value_hidden: tuple[int, ...] = (256, 256)
  activation: str = "relu"
  logits_init_scale: float = 0.01

  def __post_init__(self):
    for name in ("encoder_hidden", "value_hidden"):
      _require(all(w >= 1 for w in getattr(self, name)), f"network.{name}", "widths >= 1", getattr(self, name))
    _require(self.logits_init_scale > 0, "network.logits_init_scale", "a number > 0", self.logits_init_scale)


@dataclasses.dataclass(frozen=True)
class GaitTrainConfig(engine.SectionedConfig):
  """Everything a stage-2 run needs besides the env config, the stage-1 run and the demos.

  Attributes:
    seed: master PRNG seed.
    checkpoint_every: iterations between checkpoints (0: only the final one).
    ppo: PPO settings (vqloco.learning.sharded_ppo.PPOConfig; ``entropy_coef`` weighs the categorical entropy;
      ``teacher_coef`` / ``teacher_iterations`` kickstart the context encoder from the demos' stage-1 codes,
      vqloco.training.gait_ppo, beyond the paper, off by default).
    amp: discriminator and adversarial reward.
    network: context encoder / value sizes.
    kickstart_balance_targets: draw the kickstarting demo samples with the same total probability for each
      target height class of their contexts (sit / walk / jump; beyond the paper: the demos hold few sit and
      jump commands, e.g. 730 and 387 of 6868 pairs); False: drawn as the discriminator's reals.
    kickstart_heights: the commanded height classes (names of vqloco.motion.gaits.HEIGHT_CLASS_NAMES)
      whose demo pairs the kickstarting term draws from; the others are left to PPO alone (beyond the paper:
      e.g. ``["sit", "jump"]`` guides the rare gaits while walking and running learn from the rewards only).
    demo_start_probability: the share of training episodes that start from a demo pair's recorded state
      under its command instead of the home pose (vqloco.envs.gait_activation demo starts; needs a demos
      file with ``qpos`` / ``qvel``; beyond the paper, 0 = off).
    demo_start_heights: the commanded height classes whose demo pairs those starts are drawn from, each class
      with the same total probability.
  """

  CONFIG_NAME = "gait config"

  seed: int = 0
  checkpoint_every: int = 50
  ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
  amp: AMPConfig = dataclasses.field(default_factory=AMPConfig)
  network: ContextNetworkConfig = dataclasses.field(default_factory=ContextNetworkConfig)
  kickstart_balance_targets: bool = False
  kickstart_heights: tuple[str, ...] = gaits.HEIGHT_CLASS_NAMES
  demo_start_probability: float = 0.0
  demo_start_heights: tuple[str, ...] = ("sit", "jump")

  def __post_init__(self):
    _require(0.0 <= self.demo_start_probability <= 1.0, "demo_start_probability", "a number in [0, 1]",
             self.demo_start_probability)
    _require(len(self.demo_start_heights) > 0 and set(self.demo_start_heights) <= set(gaits.HEIGHT_CLASS_NAMES),
             "demo_start_heights", f"a non-empty list of {list(gaits.HEIGHT_CLASS_NAMES)}",
             self.demo_start_heights)
    _require(len(self.kickstart_heights) > 0 and set(self.kickstart_heights) <= set(gaits.HEIGHT_CLASS_NAMES),
             "kickstart_heights", f"a non-empty list of {list(gaits.HEIGHT_CLASS_NAMES)}",
             self.kickstart_heights)
    _require(self.seed >= 0, "seed", "an integer >= 0", self.seed)
    _require(self.checkpoint_every >= 0, "checkpoint_every", "an integer >= 0", self.checkpoint_every)

  def loss_config(self) -> ppo_lib.LossConfig:
    """PPO coefficients (the VQ terms are unused in stage 2)."""
    p = self.ppo
    return ppo_lib.LossConfig(clip_eps=p.clip_eps, value_coef=p.value_coef, entropy_coef=p.entropy_coef,
                              value_clip_eps=p.value_clip_eps, normalize_advantage=p.normalize_advantage)




# ------------------------------------------------------------------------------------------- env config


def gait_env_config_from_stage1(
    stage1_env: Any, base: gait_env.GaitActivationEnvConfig | None = None
) -> gait_env.GaitActivationEnvConfig:
  """The gait env config (``base``, default the paper's) with the stage-1 env's actuation fields
  (:data:`SHARED_ENV_FIELDS`) and randomization, so the frozen decoder drives the robot it was trained on.

  Raises:
    ValueError: the stage-1 env uses an actuation field the gait env does not have (e.g. a non-zero
      ``action_prior_gain``), so the decoder's actions would mean something else.
  """
  base = base or gait_env.default_gait_config()
  gait_fields = {f.name for f in dataclasses.fields(base)}
  changes = {}
  for name in SHARED_ENV_FIELDS + ("randomization",):
    if not hasattr(stage1_env, name):
      continue
    value = getattr(stage1_env, name)
    if name in gait_fields:
      changes[name] = value
    elif value:
      raise ValueError(f"stage-1 env config {name}={value!r} is not supported by the gait env "
                       f"(GaitActivationEnvConfig has no field {name!r}); retrain stage 1 without it")
  return dataclasses.replace(base, **changes)


def check_env_matches_stage1(env: gait_env.GaitActivationEnvConfig, stage1_env: Any) -> None:
  """Raises ValueError when the gait env's actuation differs from the stage-1 env's (naming the field)."""
  for name in SHARED_ENV_FIELDS:
    if hasattr(stage1_env, name) and hasattr(env, name) and getattr(env, name) != getattr(stage1_env, name):
      raise ValueError(f"gait env {name}={getattr(env, name)!r} differs from the stage-1 run's "
                       f"{getattr(stage1_env, name)!r}: the frozen decoder needs the same actuation")


def gait_env_config_from_dict(
    values: Mapping[str, Any], base: gait_env.GaitActivationEnvConfig | None = None
) -> gait_env.GaitActivationEnvConfig:
  """A gait env config from (partial, nested or dotted) dicts; errors name the ``env.`` key."""
  return engine.replace_fields(base or gait_env.default_gait_config(), values, "env")


def load_gait_configs(
    config_file: str | Path | None, overrides: Sequence[str], stage1_env: Any
) -> tuple[GaitTrainConfig, gait_env.GaitActivationEnvConfig]:
  """(training config, env config) from a JSON/TOML file (GaitTrainConfig sections plus an optional ``env``
  section) and ``key=value`` overrides (``env.*`` ones go to the env); the env starts from the stage-1 run's
  actuation (:func:`gait_env_config_from_stage1`).

  Raises:
    FileNotFoundError: no such config file.
    ValueError: unreadable file, unknown keys or bad values.
  """
  values = {} if config_file is None else engine.read_config_file(config_file)
  values = dict(values)
  env = gait_env_config_from_dict(values.pop("env", {}), gait_env_config_from_stage1(stage1_env))
  env_items, train_items = engine.split_overrides(overrides, "env")
  env = engine.with_overrides(env, env_items, "env")
  train = GaitTrainConfig.from_dict(values).with_overrides(train_items)
  check_env_matches_stage1(env, stage1_env)
  return train, env
