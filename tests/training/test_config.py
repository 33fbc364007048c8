"""Training config: paper defaults, dict/override construction, round trip, and clear errors."""

from __future__ import annotations

import dataclasses

import pytest

from vqloco import training


def test_defaults_carry_the_paper_values():
  cfg = training.TrainConfig()
  assert (cfg.vq.alpha, cfg.vq.beta) == (1.0, 0.25)
  assert (cfg.network.latent_size, cfg.network.num_codes) == (32, 256)
  assert cfg.network.encoder_hidden == (256, 256) and cfg.network.decoder_hidden == (256, 256)
  assert not hasattr(cfg, "action_space")  # the env config holds the actuation (one place)
  assert not cfg.vq.ema and not cfg.vq.dead_code_reinit  # beyond-paper options are off by default


def test_from_dict_accepts_sections_dotted_and_bare_keys():
  cfg = training.TrainConfig.from_dict(
      {"ppo": {"num_envs": 64}, "vq.beta": 0.5, "unroll_length": 16, "seed": 3,
       "network": {"encoder_hidden": [128, 64]}}
  )
  assert cfg.ppo.num_envs == 64 and cfg.ppo.unroll_length == 16
  assert cfg.vq.beta == 0.5 and cfg.seed == 3
  assert cfg.network.encoder_hidden == (128, 64)
  assert training.TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_with_overrides_parses_values_by_field_type():
  base = training.TrainConfig()
  cfg = base.with_overrides([
      "num_envs=128", "ppo.learning_rate=1e-3", "ema=true", "decoder_hidden=64,32",
      "value_clip_eps=0.2", "lr_schedule=linear", "checkpoint_every=5",
  ])
  assert cfg.ppo.num_envs == 128 and isinstance(cfg.ppo.num_envs, int)
  assert cfg.ppo.learning_rate == 1e-3
  assert cfg.vq.ema is True
  assert cfg.network.decoder_hidden == (64, 32)
  assert cfg.ppo.value_clip_eps == 0.2
  assert cfg.ppo.lr_schedule == "linear" and cfg.checkpoint_every == 5
  assert cfg.with_overrides(["value_clip_eps=none"]).ppo.value_clip_eps is None
  assert base.ppo.num_envs == 256  # the original is untouched
  loss = cfg.loss_config()
  assert loss.vq_codebook_term is False and loss.value_clip_eps == 0.2  # EMA replaces the codebook term


def test_configs_are_frozen():
  cfg = training.TrainConfig()
  with pytest.raises(dataclasses.FrozenInstanceError):
    cfg.seed = 1  # type: ignore[misc]


def test_unknown_key_names_the_key_and_suggests():
  with pytest.raises(ValueError, match=r"unknown config key 'num_env'.*num_envs"):
    training.TrainConfig().with_overrides(["num_env=4"])
  with pytest.raises(ValueError, match="unknown config key 'ppo.bogus'"):
    training.TrainConfig.from_dict({"ppo": {"bogus": 1}})
  with pytest.raises(ValueError, match="key=value"):
    training.TrainConfig().with_overrides(["num_envs"])


@pytest.mark.parametrize("override, key", [
    ("num_envs=-4", "ppo.num_envs"),
    ("unroll_length=0", "ppo.unroll_length"),
    ("update_epochs=-1", "ppo.update_epochs"),
    ("learning_rate=-1e-3", "ppo.learning_rate"),
    ("gamma=1.5", "ppo.gamma"),
    ("beta=-0.1", "vq.beta"),
    ("ema_decay=1.0", "vq.ema_decay"),
    ("num_codes=0", "network.num_codes"),
    ("encoder_hidden=256,-1", "network.encoder_hidden"),
    ("checkpoint_every=-2", "checkpoint_every"),
    ("lr_schedule=cosine", "ppo.lr_schedule"),
])
def test_bad_values_name_the_key(override, key):
  with pytest.raises(ValueError, match=f"config {key}: expected"):
    training.TrainConfig().with_overrides([override])


def test_wrong_types_are_rejected():
  with pytest.raises(ValueError, match="ppo.num_envs: expected an integer"):
    training.TrainConfig().with_overrides(["num_envs=abc"])
  with pytest.raises(ValueError, match="ppo.num_envs: expected an integer"):
    training.TrainConfig().with_overrides(["num_envs=2.5"])
  with pytest.raises(ValueError, match="vq.ema: expected true or false"):
    training.TrainConfig().with_overrides(["ema=1"])


def test_batch_must_divide_into_minibatches_and_devices():
  # 10 envs * 3 steps = 30 samples do not split into 4 minibatches
  with pytest.raises(ValueError, match="ppo.num_minibatches: expected a divisor of the batch .* = 30"):
    training.TrainConfig().with_overrides(["num_envs=10", "unroll_length=3", "num_minibatches=4"])
  ppo = training.PPOConfig(num_envs=6, unroll_length=4, num_minibatches=4)
  training.validate_devices(ppo, 2)  # 3 envs * 4 steps = 12 per device: fine
  with pytest.raises(ValueError, match=r"ppo.num_envs: expected a multiple of the number of devices \(4\)"):
    training.validate_devices(ppo, 4)
  ppo = training.PPOConfig(num_envs=2, unroll_length=2, num_minibatches=4)  # 4 in all, 2 per device
  with pytest.raises(ValueError, match="per-device batch 2"):
    training.validate_devices(ppo, 2)
  with pytest.raises(ValueError, match="ppo.num_envs: expected a multiple of the number of devices"):
    training.TrainConfig().with_overrides(["num_envs=6", "num_devices=4", "num_minibatches=1"])
