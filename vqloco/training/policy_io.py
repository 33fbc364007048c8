"""The self-describing run directory of a stage-1 run: its config JSON, the policy and the training state.

``train_imitation`` (vqloco.training.imitation) writes ``run_dir/config.json`` (:class:`RunConfig`)::

    {"format": 2,
     "train": TrainConfig.to_dict(),            the PPO / VQ / network settings and the seed
     "env": {...},                              ImitationEnvConfig as nested dicts (env_config_to_dict)
     "network_kwargs": {...},                   make_vq_policy_networks(**network_kwargs) rebuilds the nets
     "clips": {"file": "clips.npz", "names": [...], "sources": [...]}}

plus ``clips.npz`` (the motion library it trained on) and ``checkpoints/`` (vqloco.training.checkpoint).
:func:`load_policy` needs only the config and the latest checkpoint; :func:`load_training_state` also
rebuilds the env (from the run's clips) to restore the typed ``TrainState``. A *policy-only* run directory
(the shipped skills, ``vqloco/pretrained/NAME/stage1``, named ``pretrained:NAME`` wherever a run directory
is expected) holds ``config.json``, ``clips.npz`` and ``policy.npz`` (:func:`save_policy_file`) instead of
``checkpoints/``.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.acme import running_statistics

from vqloco import fileio, networks, paths
from vqloco import robot as robot_lib
from vqloco import robots
from vqloco.envs import base
from vqloco.envs import imitation as imitation_env
from vqloco.envs import observations
from vqloco.configs import engine
from vqloco.motion import clip as clip_lib
from vqloco.training import checkpoint, imitation_ppo
from vqloco.training.config import TrainConfig
from vqloco.validate.npz import read_npz

RUN_FORMAT = 2
RUN_FORMATS_READ = (1, 2)  # format 1: before the env config held the action space (train.action_space)
CLIPS_FILE = "clips.npz"
POLICY_FILE = "policy.npz"  # a policy-only run directory's parameters (save_policy_file)
PathLike = checkpoint.PathLike


# ------------------------------------------------------------------------------------------- env config


def env_config_to_dict(config: imitation_env.ImitationEnvConfig) -> dict[str, Any]:
  """The env config as nested JSON-able dicts (enums become their string values)."""
  def plain(value):
    if isinstance(value, enum.Enum):
      return value.value
    if isinstance(value, dict):
      return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
      return [plain(v) for v in value]
    return value

  return plain(checkpoint.to_json_dict(config, name="env"))


def env_config_from_dict(
    values: Mapping[str, Any], base: imitation_env.ImitationEnvConfig | None = None
) -> imitation_env.ImitationEnvConfig:
  """Builds an :class:`~vqloco.envs.imitation.ImitationEnvConfig` from (partial) nested dicts.

  Args:
    values: e.g. ``{"action_scale": 0.5, "randomization": {"enabled": False}}``; keys may also be dotted
      (``"randomization.enabled"``).
    base: the config the values replace fields of (default: the paper's).

  Raises:
    ValueError: an unknown key or a value of the wrong type, naming the dotted ``env.`` key.
  """
  return engine.replace_fields(base or imitation_env.default_config(), values, "env")


def with_env_overrides(
    config: imitation_env.ImitationEnvConfig, overrides: Iterable[str]
) -> imitation_env.ImitationEnvConfig:
  """A copy with ``["env.action_scale=0.5", "env.randomization.enabled=false", ...]`` applied.

  Values parse as JSON when they can (numbers, true/false, lists), else stay strings.

  Raises:
    ValueError: an item without ``=``, a key not starting with ``env.``, or a bad key/value.
  """
  inside, outside = engine.split_overrides(overrides, "env")
  if outside:
    raise ValueError(f"override {outside[0]!r}: env overrides start with 'env.'")
  return engine.with_overrides(config, inside, "env")


# ------------------------------------------------------------------------------------------- run config


@dataclasses.dataclass(frozen=True)
class RunConfig:
  """Everything needed to rebuild a run's env, networks and policy (``run_dir/config.json``).

  Attributes:
    train: the training config.
    env: the env config the run trained with (its actuation: action space, scale, prior, PD).
    network_kwargs: ``make_vq_policy_networks`` keyword arguments (JSON-able).
    clip_names: [C] names of the clips in ``run_dir/clips.npz``.
    clip_sources: where the clips came from (``builtin[:patterns]``, absolute paths, or ``clips``).
  """

  train: TrainConfig
  env: imitation_env.ImitationEnvConfig
  network_kwargs: dict[str, Any]
  clip_names: tuple[str, ...]
  clip_sources: tuple[str, ...]

  def to_dict(self) -> dict[str, Any]:
    """The JSON layout of the module docstring."""
    return {
        "format": RUN_FORMAT,
        "train": self.train.to_dict(),
        "env": env_config_to_dict(self.env),
        "network_kwargs": checkpoint.to_json_dict(self.network_kwargs, name="network_kwargs"),
        "clips": {"file": CLIPS_FILE, "names": list(self.clip_names), "sources": list(self.clip_sources)},
    }

  @classmethod
  def from_dict(cls, values: Mapping[str, Any], where: str = "run config") -> "RunConfig":
    """Parses :meth:`to_dict`'s layout; raises ValueError naming the missing or bad field."""
    missing = [k for k in ("format", "train", "env", "network_kwargs", "clips") if k not in values]
    if missing:
      raise ValueError(f"{where}: missing field(s) {missing} (not a vqloco stage-1 run directory?)")
    if values["format"] not in RUN_FORMATS_READ:
      raise ValueError(f"{where}: format {values['format']!r}, this vqloco reads formats {list(RUN_FORMATS_READ)}")
    values = upgrade_run_config(values)
    clips = values["clips"]
    if not isinstance(clips, Mapping) or "names" not in clips:
      raise ValueError(f"{where}: field 'clips' must be an object with 'names'")
    return cls(
        train=TrainConfig.from_dict(values["train"]),
        env=env_config_from_dict(values["env"]),
        network_kwargs=dict(values["network_kwargs"]),
        clip_names=tuple(clips["names"]),
        clip_sources=tuple(clips.get("sources", ())),
    )


def upgrade_run_config(values: Mapping[str, Any]) -> dict[str, Any]:
  """A run's ``config.json`` (either stage) in the current format; older formats are converted, the caller's
  mapping is not modified. Format 1 -> 2: the stage-1 ``train.action_space`` moves to ``env.action_space``
  (format 1 runs wrote the same value to both)."""
  values = copy.deepcopy(dict(values))
  if values.get("format") == 1:
    train, env = values.get("train"), values.get("env")
    if isinstance(train, dict) and "action_space" in train:
      space = train.pop("action_space")
      if isinstance(env, dict):
        env.setdefault("action_space", space)
    values["format"] = RUN_FORMAT
  return values


def load_run_config(run_dir: PathLike) -> RunConfig:
  """Reads ``run_dir/config.json`` (``run_dir`` may be ``pretrained:NAME``, vqloco.paths.resolve_run_dir).

  Raises:
    FileNotFoundError: the run directory or its config.json is missing.
    ValueError: the JSON is not a stage-1 run config.
  """
  run_dir = paths.resolve_run_dir(run_dir)
  path = run_dir / checkpoint.RUN_CONFIG_FILE
  return RunConfig.from_dict(checkpoint.read_run_config(run_dir), where=str(path))


def observation_layout(config: imitation_env.ImitationEnvConfig) -> observations.ObservationLayout:
  """The observation layout of the env of ``config`` (its robot's joint count and the future targets)."""
  return observations.ObservationLayout(robots.get_spec(config.robot).num_joints, len(config.future_offsets_s))


def make_networks(train: TrainConfig, env_config: imitation_env.ImitationEnvConfig) -> networks.VQPolicyNetworks:
  """The stage-1 networks of the env of ``env_config`` (sizes from its :func:`observation_layout`; one action
  per joint of its robot) with ``train``'s network settings."""
  layout = observation_layout(env_config)
  return networks.make_vq_policy_networks(
      layout.proprio_size, layout.future_size, layout.critic_size, action_size=layout.num_joints,
      **train.network.network_kwargs(),
  )


def networks_from_kwargs(kwargs: Mapping[str, Any]) -> networks.VQPolicyNetworks:
  """Rebuilds the networks from a run's ``network_kwargs``."""
  return networks.make_vq_policy_networks(**kwargs)


# --------------------------------------------------------------------------------------------- loading


def _path_key(path: tuple) -> tuple[str, ...]:
  out = []
  for k in path:
    for attr in ("key", "name", "idx"):
      if hasattr(k, attr):
        out.append(str(getattr(k, attr)))
        break
  return tuple(out)


def fill_like(template: Any, restored: Any, where: str = "checkpoint") -> Any:
  """``template``'s pytree structure with the leaves of the untyped nested-dict ``restored``.

  An orbax restore without a target gives dicts keyed by field names (dataclass and NamedTuple fields,
  dict keys, list indices as strings or ints); this maps them back by path.

  Raises:
    ValueError: a leaf of ``template`` is missing from ``restored`` or has another shape.
  """
  def fetch(path, leaf):
    node = restored
    for part in _path_key(path):
      if isinstance(node, Mapping) and part in node:
        node = node[part]
      elif isinstance(node, (list, tuple)) and part.isdigit() and int(part) < len(node):
        node = node[int(part)]
      else:
        raise ValueError(f"{where}: no leaf {'.'.join(_path_key(path))}")
    if np.shape(node) != np.shape(leaf):
      raise ValueError(f"{where}: leaf {'.'.join(_path_key(path))} has shape {np.shape(node)}, "
                       f"expected {np.shape(leaf)}")
    if not hasattr(leaf, "dtype"):  # a Python scalar leaf (e.g. brax's std_eps)
      return type(leaf)(np.asarray(node))
    return jnp.asarray(node, dtype=leaf.dtype)

  return jax.tree_util.tree_map_with_path(fetch, template)


@dataclasses.dataclass(frozen=True, eq=False)
class LoadedPolicy:
  """A trained stage-1 policy: ``policy(obs) -> action`` (deterministic: mean action of the nearest code).

  ``obs`` is the env's observation (``{"state", "privileged_state"}``, any layout
  ``vqloco.networks.make_observation`` accepts), batched [..., ·] or not; the action is [..., J].

  Attributes:
    run: the run's config.
    step: the checkpoint step (training iteration) the parameters come from.
    nets: the networks.
    params: network parameters.
    normalizer: observation normaliser (brax running statistics) or None.
  """

  run: RunConfig
  step: int
  nets: networks.VQPolicyNetworks
  params: dict[str, Any]
  normalizer: Any

  def __post_init__(self):
    object.__setattr__(self, "_act", jax.jit(self._outputs))

  def _outputs(self, params, normalizer, obs):
    out = self.nets.apply(params, normalizer, networks.make_observation(obs, self.nets.observation_sizes[0]))
    return out.mean, out.quantized.index

  def __call__(self, obs: Any) -> jnp.ndarray:
    """[..., J] deterministic action (policy units, before the env's ``action_scale``)."""
    return self._act(self.params, self.normalizer, obs)[0]

  def act(self, obs: Any) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(action [..., J], selected code index [...] int32)."""
    return self._act(self.params, self.normalizer, obs)


def save_policy_file(policy: LoadedPolicy, path: PathLike) -> Path:
  """Writes a policy's parameters and normaliser as one ``.npz`` (:data:`POLICY_FILE` of a policy-only run
  directory; :func:`save_policy_trees`)."""
  return save_policy_trees(path, policy.step, {"params": policy.params, "normalizer": policy.normalizer})


def save_policy_trees(path: PathLike, step: int, trees: Mapping[str, Any]) -> Path:
  """Writes pytrees (``{"params": ..., "normalizer": ... or None[, "frozen": ...]}``) as one ``.npz`` with
  arrays keyed ``<tree>/<pytree path>`` plus ``step``: a policy-only run directory's :data:`POLICY_FILE`
  (:func:`read_policy_file` reads it back)."""
  arrays: dict[str, np.ndarray] = {"step": np.asarray(step, np.int64)}
  for name, tree in trees.items():
    if tree is None:
      continue
    for key_path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
      arrays["/".join((name,) + _path_key(key_path))] = np.asarray(leaf)
  path = Path(path)
  fileio.savez_atomic(path, **arrays)
  return path


TOP_LEVEL_TREES = ("frozen",)  # policy-file trees that sit beside the learner in a training state (stage 2)


def read_policy_file(path: Path) -> dict[str, Any]:
  """The nested ``{"learner": {"params", "normalizer"}, "iteration"[, "frozen"]}`` of a
  :func:`save_policy_trees` file, shaped like an untyped checkpoint restore (for :func:`fill_like`)."""
  flat = read_npz(path, "policy file")
  learner: dict[str, Any] = {}
  for key, value in flat.items():
    if key == "step":
      continue
    node = learner
    *parents, leaf = key.split("/")
    for part in parents:
      node = node.setdefault(part, {})
    node[leaf] = value
  if "params" not in learner or "step" not in flat:
    raise ValueError(f"{path}: not a policy file (expected 'step' and 'params/...' arrays)")
  learner.setdefault("normalizer", None)
  state = {name: learner.pop(name) for name in TOP_LEVEL_TREES if name in learner}
  return {"learner": learner, "iteration": flat["step"], **state}


def is_policy_only(run_dir: Path) -> bool:
  """Whether ``run_dir`` is a policy-only run directory (:data:`POLICY_FILE`, no checkpoints)."""
  return (run_dir / POLICY_FILE).is_file() and not (run_dir / checkpoint.CHECKPOINTS_DIR).is_dir()


def load_policy_state(run_dir: Path, step: int | None = None) -> dict[str, Any]:
  """The untyped saved state of either stage's run: its latest (or ``step``) checkpoint, or the
  :data:`POLICY_FILE` of a policy-only run directory (:func:`read_policy_file`).

  Raises:
    FileNotFoundError: no complete checkpoint.
    ValueError: a ``step`` asked of a policy-only run directory, or an unreadable policy file.
  """
  if is_policy_only(run_dir):
    if step is not None:
      raise ValueError(f"{run_dir} is a policy-only run directory ({POLICY_FILE}); it has no step {step}")
    return read_policy_file(run_dir / POLICY_FILE)
  return checkpoint.load_checkpoint(run_dir, step)[0]


def load_policy(run_dir: PathLike, step: int | None = None) -> LoadedPolicy:
  """Rebuilds a run's policy from ``run_dir/config.json`` and its latest (or ``step``) checkpoint, or from
  ``run_dir/policy.npz`` in a policy-only run directory (the shipped skills: ``pretrained:NAME``).

  Raises:
    FileNotFoundError: no run directory, config.json or complete checkpoint / policy file.
    ValueError: a config that is not a stage-1 run's, or a checkpoint without the expected leaves.
  """
  run_dir = paths.resolve_run_dir(run_dir)
  run = load_run_config(run_dir)
  nets = networks_from_kwargs(run.network_kwargs)
  state = load_policy_state(run_dir, step)
  if "learner" not in state:
    raise ValueError(f"checkpoint of {run_dir} holds no 'learner' (not a stage-1 training state)")
  learner = state["learner"]
  params = fill_like(jax.eval_shape(nets.init, jax.random.PRNGKey(0)), learner["params"],
                     f"{run_dir} params")
  normalizer = None
  if learner.get("normalizer") is not None and run.train.ppo.normalize_observations:
    p, f, c = nets.observation_sizes
    template = running_statistics.init_state(
        networks.Observation(jnp.zeros(p), jnp.zeros(f), jnp.zeros(c))
    )
    normalizer = fill_like(template, learner["normalizer"], f"{run_dir} normalizer")
  step = int(np.asarray(state["iteration"])) if step is None else step
  return LoadedPolicy(run=run, step=step, nets=nets, params=params, normalizer=normalizer)


def read_run_clips(run_dir: PathLike) -> list[clip_lib.MotionClip]:
  """The clips a run trained on (``run_dir/clips.npz``; ``run_dir`` may be ``pretrained:NAME``)."""
  path = paths.resolve_run_dir(run_dir) / CLIPS_FILE
  if not path.is_file():
    raise FileNotFoundError(f"run clips not found: {path}")
  return clip_lib.read_clips_file(path)[0]


def make_physics(config: imitation_env.ImitationEnvConfig) -> base.Physics:
  """The MJX physics of the env's robot on its flat-ground scene with the env's PD config."""
  return base.make_physics(config.pd, robot=config.robot)


def make_library(clips: Sequence[clip_lib.MotionClip], robot: robot_lib.RobotModel) -> clip_lib.MotionLibrary:
  """The flat-array library (uniform clip weights)."""
  return clip_lib.MotionLibrary.from_clips(list(clips), robot)


def make_env(
    clips: Sequence[clip_lib.MotionClip], config: imitation_env.ImitationEnvConfig
) -> imitation_env.ImitationEnv:
  """The stage-1 env on ``clips``."""
  physics = make_physics(config)
  return imitation_env.ImitationEnv(make_library(clips, physics.robot), config, physics)


def abstract_train_state(train: TrainConfig, env: imitation_env.ImitationEnv, nets: Any) -> Any:
  """Shape/dtype/sharding tree of the run's ``TrainState`` (the checkpoint restore target)."""
  return jax.eval_shape(imitation_ppo.make_train(train, env, nets).init, jax.random.PRNGKey(0))


def load_training_state(run_dir: PathLike, step: int | None = None) -> Any:
  """The typed ``TrainState`` (a pytree) of a run's latest (or ``step``) checkpoint.

  Rebuilds the env from ``run_dir/clips.npz`` to know the state's structure (a few seconds); the run's
  config is :func:`load_run_config`.

  Raises:
    FileNotFoundError: no run directory, config, clips file or complete checkpoint.
    ValueError: the checkpoint does not match the run's structure.
  """
  run = load_run_config(run_dir)
  env = make_env(read_run_clips(run_dir), run.env)
  nets = networks_from_kwargs(run.network_kwargs)
  target = abstract_train_state(run.train, env, nets)
  return checkpoint.load_checkpoint(run_dir, step, target=target)[0]
