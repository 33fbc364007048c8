"""The stage-1 PPO iteration on the toy ReachEnv of tests/training/test_ppo_loop.py through the real host loop
(run folder, orbax checkpoints, metrics, resume), as one process or as one of several launched by
vqloco.launch: ``python tests/multiprocess_toy_run.py RUN_DIR ITERATIONS [--resume]``; SIGINT / SIGTERM stop it
at the next iteration boundary (vqloco.interrupt).

Used by tests/test_multiprocess.py to compare 2 processes x 1 device with 1 process x 2 devices in seconds
rather than the minutes an MJX compile takes."""

import sys
from pathlib import Path

import vqloco  # noqa: F401  (XLA flags)
from vqloco import distributed

distributed.initialize_from_env()

import jax  # noqa: E402

from tests.training.test_ppo_loop import SMALL_NETS, ReachEnv, make_nets  # noqa: E402
from vqloco import interrupt, training  # noqa: E402
from vqloco.training import host_loop  # noqa: E402

SETTINGS = ["num_envs=16", "unroll_length=8", "num_minibatches=4", "update_epochs=2", "checkpoint_every=2",
            "ema=true", "dead_code_reinit=true", "seed=3"] + SMALL_NETS

run_dir, iterations, resume = Path(sys.argv[1]), int(sys.argv[2]), "--resume" in sys.argv[3:]
cfg = training.TrainConfig().with_overrides(SETTINGS)
trainer = training.make_train(cfg, ReachEnv(), make_nets(cfg))
config = {"train": cfg.to_dict()}
start_step = host_loop.prepare_run_dir(run_dir, config, resume)
state, start, extra = host_loop.initial_state(trainer.init, cfg.seed, run_dir, start_step is not None, config)
loop = host_loop.LoopConfig(run_dir=run_dir, run_config=config, checkpoint_every=cfg.checkpoint_every,
                            steps_per_iteration=cfg.ppo.num_envs * cfg.ppo.unroll_length, progress=False)
with interrupt.stop_on_signals() as stop:
  print(f"started process {jax.process_index()}", flush=True)
  summary = host_loop.run_training(loop, trainer.step, state, start, extra, iterations, None, stop=stop,
                                   resumed=start_step is not None)
print(f"done process {jax.process_index()} of {jax.process_count()}, {jax.device_count()} devices, "
      f"iterations {summary['iterations']}, stopped by {summary['stopped_by']}", flush=True)
