"""Checkpoints: bitwise round trip (typed and raw PRNG keys), atomic commit, crash leftovers, pruning, errors."""

from __future__ import annotations

import dataclasses
import json
import shutil
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from flax import struct

from vqloco.training import checkpoint as ckpt


@struct.dataclass
class Learner:
  params: dict
  opt_state: Any
  ema: Any  # None here, as in the loop when EMA codebooks are off
  key: jax.Array


class Sampler(NamedTuple):
  scores: jnp.ndarray
  counts: jnp.ndarray
  done: jnp.ndarray


@dataclasses.dataclass(frozen=True)
class NetCfg:
  hidden: tuple[int, ...] = (8, 8)
  latent: int = 4


CONFIG = {"network": {"hidden": (8, 8), "latent": 4}, "ppo": {"num_envs": 4, "learning_rate": 3e-4}}


def make_state(seed: int = 0) -> dict:
  """A small pytree with every leaf kind the training state has."""
  key = jax.random.key(seed)
  k1, k2, k3 = jax.random.split(key, 3)
  params = {"w": jax.random.normal(k1, (3, 2)), "b": jnp.array([np.nan, -0.0], jnp.float32)}
  opt = optax.adam(1e-3)
  opt_state = opt.update(jax.tree.map(jnp.ones_like, params), opt.init(params), params)[1]
  return {
      "learner": Learner(params=params, opt_state=opt_state, ema=None, key=k2),
      "sampler": Sampler(
          scores=jax.random.uniform(k3, (5,)),
          counts=jnp.array([0, 1, 2, 2**31 - 1, -7], jnp.int32),
          done=jnp.array([True, False, True]),
      ),
      "raw_key": jax.random.PRNGKey(seed + 11),  # legacy uint32[2] key
      "hashes": jnp.array([0, 2**32 - 1], jnp.uint32),
      "iteration": jnp.int32(seed + 40),
  }


def bits(x: Any) -> np.ndarray:
  """Leaf as raw bytes, so NaN and -0.0 compare bitwise."""
  if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
    x = jax.random.key_data(x)
  return np.asarray(x).reshape(-1).view(np.uint8)


def assert_bitwise_equal(a: Any, b: Any) -> None:
  assert jax.tree.structure(a) == jax.tree.structure(b)
  for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
    assert x.dtype == y.dtype and x.shape == y.shape
    np.testing.assert_array_equal(bits(x), bits(y))


def snapshot(folder) -> dict:
  return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
  """A run dir with steps 10 and 20 saved by one Checkpointer (keep=None)."""
  run_dir = tmp_path_factory.mktemp("run")
  with ckpt.Checkpointer(run_dir, keep=None) as checkpointer:
    checkpointer.save(10, make_state(1), config=CONFIG, extra_json={"walltime_s": 1.5})
    checkpointer.save(20, make_state(2), config=CONFIG, extra_json={"walltime_s": 3.0, "env_steps": 80})
  return run_dir


def test_round_trip_with_target_is_bitwise(saved_run):
  expected = make_state(2)
  state, config = ckpt.load_checkpoint(saved_run, target=make_state(5))  # values of the target don't matter
  assert_bitwise_equal(state, expected)
  assert isinstance(state["learner"], Learner) and isinstance(state["sampler"], Sampler)
  assert isinstance(state["learner"].opt_state[0], optax.ScaleByAdamState)
  assert state["learner"].ema is None
  # the typed key is a typed key again, of the same impl, and draws the same numbers
  assert jax.random.key_impl(state["learner"].key) == jax.random.key_impl(expected["learner"].key)
  np.testing.assert_array_equal(
      jax.random.uniform(state["learner"].key, (4,)), jax.random.uniform(expected["learner"].key, (4,))
  )
  assert state["raw_key"].dtype == jnp.uint32 and state["raw_key"].shape == (2,)
  assert config == json.loads(json.dumps(ckpt.to_json_dict(CONFIG)))  # tuples come back as lists
  assert config["network"]["hidden"] == [8, 8]
  assert ckpt.load_extra_json(saved_run) == {"walltime_s": 3.0, "env_steps": 80}
  assert ckpt.load_extra_json(saved_run, step=10) == {"walltime_s": 1.5}


def test_round_trip_with_abstract_target(saved_run):
  abstract = jax.eval_shape(lambda: make_state(0))  # ShapeDtypeStructs without shardings
  state, _ = ckpt.load_checkpoint(saved_run, step=10, target=abstract)
  assert_bitwise_equal(state, make_state(1))


def test_raw_restore_gives_nested_dicts(saved_run):
  state, _ = ckpt.load_checkpoint(saved_run)
  expected = make_state(2)
  assert set(state) == {"learner", "sampler", "raw_key", "hashes", "iteration"}
  assert set(state["learner"]) == {"params", "opt_state", "ema", "key"}
  assert set(state["sampler"]) == {"scores", "counts", "done"}
  assert state["sampler"]["done"].dtype == jnp.bool_ and state["hashes"].dtype == jnp.uint32
  np.testing.assert_array_equal(bits(state["learner"]["params"]["b"]), bits(expected["learner"].params["b"]))
  np.testing.assert_array_equal(state["sampler"]["counts"], expected["sampler"].counts)
  assert jax.dtypes.issubdtype(state["learner"]["key"].dtype, jax.dtypes.prng_key)
  np.testing.assert_array_equal(bits(state["learner"]["key"]), bits(expected["learner"].key))
  assert int(state["iteration"]) == 42
  # optax's (ScaleByAdamState, EmptyState) tuple -> [dict, None]
  np.testing.assert_array_equal(state["learner"]["opt_state"][0]["count"], 1)


def test_layout_and_latest(saved_run):
  assert ckpt.all_steps(saved_run) == [10, 20]
  assert ckpt.latest_step(saved_run) == 20
  folder = ckpt.step_dir(saved_run, 20)
  assert folder.name == "000000000020"
  for name in ("commit_success.txt", "state", "config/config.json", "extra/extra.json"):
    assert (folder / name).exists(), name


def test_loading_never_modifies_the_run(saved_run):
  before = snapshot(saved_run)
  ckpt.latest_step(saved_run)
  ckpt.load_checkpoint(saved_run)
  ckpt.load_checkpoint(saved_run, step=10, target=make_state(0))
  ckpt.load_extra_json(saved_run)
  with pytest.raises(ValueError):
    ckpt.load_checkpoint(saved_run, target={"other": jnp.zeros(3)})
  assert snapshot(saved_run) == before


def test_crash_leftovers_are_ignored(tmp_path, monkeypatch):
  run_dir = tmp_path / "run"
  ckpt.save_checkpoint(run_dir, 1, make_state(1), config=CONFIG)
  # A real interrupted write: everything written, then the process "dies" at orbax's commit rename.
  from orbax.checkpoint._src.path import async_path

  async def crash(*args, **kwargs):
    raise RuntimeError("simulated crash before the commit rename")

  monkeypatch.setattr(async_path, "rename", crash)
  with pytest.raises(RuntimeError, match="simulated crash"):
    ckpt.save_checkpoint(run_dir, 2, make_state(2), config=CONFIG)
  monkeypatch.undo()
  leftovers = [p.name for p in ckpt.checkpoints_dir(run_dir).iterdir() if "orbax-checkpoint-tmp" in p.name]
  assert len(leftovers) == 1 and leftovers[0].startswith("000000000002.")
  # A final-named folder without its commit marker (what a non-atomic file system can leave).
  partial = ckpt.checkpoints_dir(run_dir) / "000000000003"
  shutil.copytree(ckpt.step_dir(run_dir, 1), partial)
  (partial / "commit_success.txt").unlink()

  assert ckpt.all_steps(run_dir) == [1] and ckpt.latest_step(run_dir) == 1
  state, _ = ckpt.load_checkpoint(run_dir, target=make_state(0))
  assert_bitwise_equal(state, make_state(1))
  with pytest.raises(ValueError, match=r"000000000003 is incomplete: no commit_success.txt"):
    ckpt.load_checkpoint(run_dir, step=3)
  with pytest.raises(FileNotFoundError, match=r"no checkpoint for step 2 .*complete steps: \[1\]"):
    ckpt.load_checkpoint(run_dir, step=2)

  # The next save replaces the partial folder and sweeps the crashed temporary one.
  ckpt.save_checkpoint(run_dir, 3, make_state(3), config=CONFIG)
  assert ckpt.all_steps(run_dir) == [1, 3]
  assert_bitwise_equal(ckpt.load_checkpoint(run_dir, target=make_state(0))[0], make_state(3))
  assert not [p for p in ckpt.checkpoints_dir(run_dir).iterdir() if "tmp" in p.name]


def test_keep_last_n(tmp_path):
  with ckpt.Checkpointer(tmp_path, keep=2) as checkpointer:
    kept = {1: [1], 2: [1, 2], 3: [2, 3], 4: [3, 4]}
    for step in (1, 2, 3, 4):
      checkpointer.save(step, {"x": jnp.full(2, step, jnp.int32)}, config={"step": step})
      assert checkpointer.all_steps() == kept[step]
  assert sorted(p.name for p in ckpt.checkpoints_dir(tmp_path).iterdir()) == ["000000000003", "000000000004"]
  state, config = ckpt.load_checkpoint(tmp_path, step=3)
  np.testing.assert_array_equal(state["x"], [3, 3])
  assert config == {"step": 3}


def test_mjx_data_with_zero_size_fields_round_trips(tmp_path, physics):
  from vqloco._runtime import import_mjx

  data = import_mjx().make_data(physics.mjx_model)
  data = jax.tree.map(lambda x: jnp.stack([x, ~x] if x.dtype == jnp.bool_ else [x, x + 1]), data)  # [2, ...]
  assert data.act.shape == (2, 0) and data.mocap_pos.shape == (2, 0, 3)  # orbax alone refuses these
  ckpt.save_checkpoint(tmp_path, 1, {"env_state": data}, config=CONFIG)
  layout = json.loads((ckpt.step_dir(tmp_path, 1) / "layout" / "layout.json").read_text())
  assert layout["zero_size"]["env_state.mocap_pos"] == {"shape": [2, 0, 3], "dtype": "float32"}
  restored, _ = ckpt.load_checkpoint(tmp_path, target={"env_state": data})
  assert type(restored["env_state"]) is type(data)
  assert_bitwise_equal(restored, {"env_state": data})
  raw, _ = ckpt.load_checkpoint(tmp_path)
  assert raw["env_state"]["mocap_pos"].shape == (2, 0, 3) and raw["env_state"]["eq_active"].dtype == jnp.bool_
  wrong = {"env_state": data.replace(act=jnp.zeros((2, 1)))}
  with pytest.raises(ValueError, match=r"env_state.act: saved shape \(2, 0\), target \(2, 1\)"):
    ckpt.load_checkpoint(tmp_path, target=wrong)


def test_relative_run_dir(tmp_path, monkeypatch):
  monkeypatch.chdir(tmp_path)
  ckpt.save_checkpoint("rel_run", 7, {"x": jnp.arange(3)}, config={"a": 1})
  assert ckpt.latest_step("rel_run") == 7
  np.testing.assert_array_equal(ckpt.load_checkpoint("rel_run")[0]["x"], [0, 1, 2])


def test_async_save_copies_arrays_before_returning(tmp_path):
  state = {"w": jnp.arange(6.0).reshape(2, 3), "key": jax.random.key(3)}
  expected = jax.tree.map(lambda x: x.copy(), state)
  with ckpt.Checkpointer(tmp_path, async_save=True) as checkpointer:
    checkpointer.save(5, state, config=CONFIG)
    for leaf in jax.tree.leaves(state):
      leaf.delete()  # what buffer donation does to the state right after the save
  assert_bitwise_equal(ckpt.load_checkpoint(tmp_path, target=expected)[0], expected)


def test_run_config_round_trip(tmp_path):
  path = ckpt.write_run_config(tmp_path / "new_run", {"net": NetCfg(), "seed": np.int64(3)})
  assert path == tmp_path / "new_run" / "config.json"
  assert ckpt.read_run_config(tmp_path / "new_run") == {"net": {"hidden": [8, 8], "latent": 4}, "seed": 3}
  ckpt.write_run_config(tmp_path / "new_run", NetCfg(latent=7))  # atomic overwrite, no temp files left
  assert ckpt.read_run_config(tmp_path / "new_run") == {"hidden": [8, 8], "latent": 7}
  assert [p.name for p in (tmp_path / "new_run").iterdir()] == ["config.json"]


def test_config_differences():
  saved = {"ppo": {"num_envs": 4, "lr": 1e-3}, "seed": 0, "tags": [1, 2]}
  assert ckpt.config_differences(saved, saved) == []
  assert ckpt.config_differences(saved, {"ppo": {"num_envs": 4.0, "lr": 1e-3}, "seed": 0, "tags": (1, 2)}) == []
  other = {"ppo": {"num_envs": 8, "lr": 1e-3, "extra": 1}, "seed": 0}
  assert ckpt.config_differences(saved, other) == ["ppo.extra", "ppo.num_envs", "tags"]
  # an option added after the run was saved: forgiven only at its default, and only when missing from the saved
  newer = {"ppo": {"num_envs": 4, "lr": 1e-3, "heights": ("sit", "walk")}, "seed": 0, "tags": [1, 2]}
  defaults = {"ppo": {"heights": ["sit", "walk"], "lr": 3e-4}}
  assert ckpt.config_differences(saved, newer) == ["ppo.heights"]
  assert ckpt.config_differences(saved, newer, defaults) == []
  newer["ppo"]["heights"] = ["sit"]
  assert ckpt.config_differences(saved, newer, defaults) == ["ppo.heights"]
  assert ckpt.config_differences(saved, {**saved, "ppo": {"num_envs": 4, "lr": 3e-4}}, defaults) == ["ppo.lr"]


def test_errors_name_the_path_and_problem(tmp_path, saved_run):
  with pytest.raises(FileNotFoundError, match=r"run directory .*nowhere does not exist"):
    ckpt.load_checkpoint(tmp_path / "nowhere")
  with pytest.raises(FileNotFoundError, match=r"run directory .*nowhere does not exist"):
    ckpt.latest_step(tmp_path / "nowhere")
  (tmp_path / "empty").mkdir()
  assert ckpt.latest_step(tmp_path / "empty") is None
  with pytest.raises(FileNotFoundError, match=r"no complete checkpoint in .*empty/checkpoints"):
    ckpt.load_checkpoint(tmp_path / "empty")
  with pytest.raises(FileNotFoundError, match="run config not found"):
    ckpt.read_run_config(tmp_path / "empty")

  wrong = make_state(0)
  wrong["learner"] = wrong["learner"].replace(ema={"codebook": jnp.zeros((2, 2))})
  del wrong["hashes"]
  with pytest.raises(ValueError, match=r"000000000020/state does not match the target structure: "
                     r"missing in the checkpoint: learner.ema.codebook; saved but not in the target: hashes"):
    ckpt.load_checkpoint(saved_run, target=wrong)
  wrong = make_state(0)
  wrong["sampler"] = wrong["sampler"]._replace(scores=jnp.zeros(6), counts=jnp.zeros(5, jnp.float32))
  with pytest.raises(ValueError, match=r"sampler.counts: saved dtype int32, target float32; "
                     r"sampler.scores: saved shape \(5,\), target \(6,\)"):
    ckpt.load_checkpoint(saved_run, target=wrong)
  with pytest.raises(ValueError, match=r"different config; differing keys: \['ppo.num_envs'\]"):
    ckpt.load_checkpoint(saved_run, expected_config={**CONFIG, "ppo": {"num_envs": 8, "learning_rate": 3e-4}})

  corrupt = tmp_path / "corrupt"
  shutil.copytree(saved_run, corrupt)
  (ckpt.step_dir(corrupt, 20) / "state" / "_METADATA").unlink()
  with pytest.raises(ValueError, match=r"000000000020/state is corrupt"):
    ckpt.load_checkpoint(corrupt)
  (ckpt.step_dir(corrupt, 10) / "config" / "config.json").write_text("{not json")
  with pytest.raises(ValueError, match=r"000000000010/config/config.json is not valid JSON"):
    ckpt.load_checkpoint(corrupt, step=10)


def test_save_rejects_bad_input(tmp_path, saved_run):
  with pytest.raises(ValueError, match=r"step must be an int >= 0, got -1"):
    ckpt.save_checkpoint(tmp_path, -1, {"x": jnp.zeros(1)}, config={})
  with pytest.raises(ValueError, match=r"config.ppo.schedule: .* value <built-in function len> has no JSON form"):
    ckpt.save_checkpoint(tmp_path, 1, {"x": jnp.zeros(1)}, config={"ppo": {"schedule": len}})
  with pytest.raises(ValueError, match=r"keep must be None or an int >= 1, got 0"):
    ckpt.Checkpointer(tmp_path, keep=0)
  run_dir = tmp_path / "copy"
  shutil.copytree(saved_run, run_dir)
  with pytest.raises(ValueError, match=r"cannot save step 20 .*step 20 is already saved"):
    ckpt.save_checkpoint(run_dir, 20, make_state(0), config=CONFIG)
  with pytest.raises(ValueError, match=r"cannot save step 15 .*step 20 is already saved"):
    ckpt.save_checkpoint(run_dir, 15, make_state(0), config=CONFIG)
  assert ckpt.all_steps(run_dir) == [10, 20]


@jax.jit
def toy_iteration(state: dict) -> tuple[dict, jnp.ndarray]:
  key, key_noise = jax.random.split(state["key"])
  w = state["w"] - 0.1 * state["w"] + 0.05 * jax.random.normal(key_noise, state["w"].shape)
  return {"w": w, "key": key, "iteration": state["iteration"] + 1}, jnp.sum(w**2)


def run_toy(run_dir, until: int, *, resume: bool) -> dict:
  """A host loop as the trainer runs it: iterate, log every iteration, checkpoint every 2."""
  from vqloco.training import metrics_log as log_lib

  state = {"w": jnp.ones(4), "key": jax.random.key(0), "iteration": jnp.int32(0)}
  start = 0
  if resume:
    start = ckpt.latest_step(run_dir)
    state, _ = ckpt.load_checkpoint(run_dir, target=state)
  with ckpt.Checkpointer(run_dir, keep=2) as checkpointer, log_lib.MetricsLogger(
      run_dir, tensorboard=False, resume_from_step=start if resume else None) as logger:
    for it in range(start + 1, until + 1):
      state, loss = toy_iteration(state)
      logger.log(it, {"train/loss": loss})
      if it % 2 == 0:
        checkpointer.save(it, state, config={"every": 2})
  return state


def test_resumed_toy_run_equals_uninterrupted(tmp_path):
  straight = run_toy(tmp_path / "straight", 7, resume=False)
  run_toy(tmp_path / "killed", 5, resume=False)  # "killed" after iteration 5; last checkpoint at 4
  resumed = run_toy(tmp_path / "killed", 7, resume=True)
  assert int(resumed["iteration"]) == 7
  assert_bitwise_equal(resumed, straight)
  csv = (tmp_path / "killed" / "metrics.csv").read_text()
  assert csv == (tmp_path / "straight" / "metrics.csv").read_text() and len(csv.splitlines()) == 8
  assert ckpt.all_steps(tmp_path / "killed") == [4, 6] == ckpt.all_steps(tmp_path / "straight")
