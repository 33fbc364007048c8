"""Golden values: both training stages reproduce what the code produced before the one-PPO-core refactor.

``data/golden_toy.npz`` holds, from the code of commit 4a6666b (the two mirrored loops ppo_loop.py /
gait_loop.py), the parameters, normalisers, EMA / discriminator state and every metric of 3 iterations of:

* stage 1 on the toy ReachEnv with the EMA codebook, dead-code re-init and adaptive KL;
* stage 1 with the kickstarting teacher, dead-code re-init and the linear learning-rate schedule;
* stage 2 on the toy context env with kickstarting (balanced code draws), observation normalisation and two
  discriminator epochs.

``data/golden_mjx.npz`` holds, from the same commit, the tiny MJX runs of tests/training/gait_helpers (stage 1
on the built-in stand/walk clips for 2 iterations, its demos, stage 2 for 4 iterations through the CLI): the
learners' and the discriminator's parameters and statistics and the demo pairs. Those runs are built once
per pytest process and shared with the other stage-2 tests, so the check costs nothing extra.

Measured on the 2-core x86-64 dev machine (XLA:CPU), the refactored code reproduces both files bitwise; the
toy runs are compared to 1e-6 relative (1e-7 absolute) so that another CPU's last-bit differences (other SIMD
widths change float summation order) do not fail them, the MJX runs to 1e-2 of each array's largest magnitude
(``MJX_SCALE_TOL``: contact physics amplify those differences, measured on a second host). Re-record (``python tests/training/test_golden.py``) only
for an intended change of behaviour.
"""

from __future__ import annotations

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.training import gait_helpers as helpers
from tests.training.test_gait_training import ToyContextEnv
from tests.training.test_ppo_loop import ReachEnv, SMALL_NETS, make_nets
from vqloco import networks, training
from vqloco.networks import context as context_lib
from vqloco.networks import discriminator as disc_lib
from vqloco.training import checkpoint, gait_config, gait_ppo

DATA = Path(__file__).resolve().parent / "data"
TOY_FILE, MJX_FILE = DATA / "golden_toy.npz", DATA / "golden_mjx.npz"
ITERATIONS = 3
RTOL, ATOL = 1e-6, 1e-7
# The MJX runs on another x86-64 host (2026-12-21, a fresh machine): contact physics amplify last-bit
# differences, so after 2 stage-1 and 4 stage-2 iterations 14 of 63 arrays stayed bitwise and the others moved by
# at most 3e-3 of their array's largest magnitude (the stage-2 encoder's first kernel: 4.4e-4 of 0.159), up to 4 %
# elementwise on near-zero entries. Those arrays are compared to 1e-2 of their largest magnitude; integer arrays
# (codes, clip ids, gait classes, the iteration) exactly. A behaviour change moves them by O(1) of it.
MJX_SCALE_TOL = 1e-2
KEPT = ("params", "normalizer", "ema", "iteration", "metrics")  # opt state and env states follow from these


class TeacherReachEnv(ReachEnv):
  """ReachEnv with a kickstarting teacher: the clipped step toward the target."""

  def teacher_action(self, proprio, future):
    return jnp.clip(future / 0.2, -1.0, 1.0)


STAGE1 = {
    "s1_ema_reinit": (ReachEnv, ["num_envs=8", "unroll_length=8", "num_minibatches=4", "update_epochs=2",
                                 "ema=true", "dead_code_reinit=true", "seed=1"]),
    "s1_teacher": (TeacherReachEnv, ["num_envs=8", "unroll_length=8", "num_minibatches=2", "update_epochs=2",
                                     "teacher_coef=1", "teacher_iterations=2", "dead_code_reinit=true",
                                     "lr_schedule=linear", "num_iterations=3"]),
}
STAGE2_KICK = ["ppo.teacher_coef=2", "ppo.teacher_iterations=2", "ppo.normalize_observations=true",
               "amp.balance_gaits=false", "amp.update_epochs=2"]


def _leaves(prefix: str, tree) -> dict[str, np.ndarray]:
  flat = jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]
  return {f"{prefix}{jax.tree_util.keystr(p)}": np.asarray(x) for p, x in flat}


def _kept(values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
  return {k: v for k, v in values.items() if any(f".{name}" in k or f"/{name}" in k for name in KEPT)
          and ".opt_state" not in k and ".env_state" not in k}


def toy_stage1(name: str) -> dict[str, np.ndarray]:
  env_cls, overrides = STAGE1[name]
  cfg = training.TrainConfig().with_overrides(overrides + SMALL_NETS)
  trainer = training.make_train(cfg, env_cls(), make_nets(cfg))
  state, out = trainer.init(jax.random.PRNGKey(cfg.seed)), {}
  for i in range(ITERATIONS):
    state, metrics = trainer.step(state)
    out.update(_leaves(f"{name}/metrics{i}/", metrics))
  return _kept({**out, **_leaves(f"{name}/state", state)})


def toy_stage2() -> dict[str, np.ndarray]:
  k, p = 6, 4
  stage1 = networks.make_vq_policy_networks(p, 2, 3, action_size=3, latent_size=2, num_codes=k,
                                            encoder_hidden=(8,), decoder_hidden=(16,), value_hidden=(8,),
                                            decoder_output_scale=1.0, codebook_init_scale=1.0)
  frozen = context_lib.make_frozen_decoder(stage1.init(jax.random.PRNGKey(0)), None, p)
  nets = context_lib.make_context_networks(stage1, k, p + k, encoder_hidden=(32,), value_hidden=(32,))
  code_actions = nets.decode(frozen, jnp.zeros((k, p)), jnp.arange(k))
  disc_nets = disc_lib.make_discriminator_networks(p, 3, hidden_sizes=(16,))
  config = gait_config.GaitTrainConfig().with_overrides(
      ["num_envs=16", "unroll_length=8", "ppo.num_minibatches=2", "ppo.update_epochs=2", "amp.num_minibatches=2",
       "ppo.entropy_coef=0.01", *STAGE2_KICK])
  trainer = gait_ppo.make_gait_train(config, ToyContextEnv(code_actions, p), nets, disc_nets, frozen)
  gait = np.arange(k) % 3
  demos = gait_ppo.DemoPairs(
      jnp.zeros((k, p)) + jnp.arange(k)[:, None] * 0.1, code_actions,
      jnp.asarray(gait_ppo.demo_sampling_cdf(gait, True)), jnp.arange(k), jnp.eye(k),
      jnp.asarray(gait_ppo.demo_sampling_cdf(gait % 2, True)))
  state, out = trainer.init(jax.random.PRNGKey(2)), {}
  for i in range(ITERATIONS):
    state, metrics = trainer.step(state, demos)
    out.update(_leaves(f"s2_kick/metrics{i}/", metrics))
  disc = {"params": state.disc.params, "normalizer": state.disc.normalizer}
  return _kept({**out, **_leaves("s2_kick/state", state.learner), **_leaves("s2_kick/disc", disc),
                **_leaves("s2_kick/state", {"iteration": state.iteration})})


def mjx_runs() -> dict[str, np.ndarray]:
  """The helpers' tiny MJX runs as flat arrays (names of the untyped checkpoint restore)."""
  out = {}
  stage1, _ = checkpoint.load_checkpoint(helpers.stage1_run())
  out.update(_leaves("stage1/", {k: stage1["learner"][k] for k in ("params", "normalizer")}))
  demos = np.load(helpers.demos_file())
  out.update({f"demos/{k}": demos[k] for k in ("proprio", "action", "gait", "clip_id", "code", "context")})
  gait, _ = checkpoint.load_checkpoint(helpers.gait_runs()[0])
  out.update(_leaves("gait/", {"learner": {k: gait["learner"][k] for k in ("params", "normalizer")},
                               "disc": {k: gait["disc"][k] for k in ("params", "normalizer")},
                               "iteration": gait["iteration"]}))
  return out


def _assert_matches(
    reference_file: Path, values: dict[str, np.ndarray], prefix: str = "", scale_tol: float | None = None
) -> None:
  """Every array of ``reference_file`` under ``prefix`` equals ``values``'s to RTOL / ATOL, or, with
  ``scale_tol``, floats to ``scale_tol`` of the array's largest magnitude (integers exactly)."""
  reference = np.load(reference_file)
  names = [k for k in reference.files if k.startswith(prefix)]
  assert names and set(names) == {k for k in values if k.startswith(prefix)}
  exact = 0
  for name in names:
    ref = reference[name]
    if scale_tol is None:
      np.testing.assert_allclose(values[name], ref, rtol=RTOL, atol=ATOL, err_msg=name)
    elif np.issubdtype(ref.dtype, np.floating):
      scale = float(np.abs(ref).max()) if ref.size else 0.0
      np.testing.assert_allclose(values[name], ref, rtol=0, atol=scale_tol * scale + ATOL, err_msg=name)
    else:
      np.testing.assert_array_equal(values[name], ref, err_msg=name)
    exact += int(np.array_equal(values[name], ref))
  print(f"{reference_file.name} {prefix or 'all'}: {len(names)} arrays match, {exact} bitwise")


@pytest.mark.parametrize("name", sorted(STAGE1))
def test_stage1_loop_reproduces_the_golden_toy_runs(name):
  _assert_matches(TOY_FILE, toy_stage1(name), f"{name}/")


def test_stage2_loop_reproduces_the_golden_toy_run():
  _assert_matches(TOY_FILE, toy_stage2(), "s2_kick/")


def test_mjx_runs_reproduce_the_golden_values():
  """Stage-1 params and normaliser, the recorded demos and the stage-2 learner and discriminator of the
  helpers' tiny MJX runs (real env, CLI path) equal the pre-refactor code's."""
  values = mjx_runs()
  assert int(values["gait/['iteration']"]) == helpers.GAIT_ITERATIONS
  _assert_matches(MJX_FILE, values, scale_tol=MJX_SCALE_TOL)


if __name__ == "__main__":  # re-record the references with the current code
  DATA.mkdir(exist_ok=True)
  toy = {}
  for run in sorted(STAGE1):
    toy.update(toy_stage1(run))
  toy.update(toy_stage2())
  np.savez_compressed(TOY_FILE, **toy)
  np.savez_compressed(MJX_FILE, **mjx_runs())
  print(f"wrote {TOY_FILE} ({len(toy)} arrays) and {MJX_FILE}", file=sys.stderr)
