"""Where the training score and the evaluation protocol's score part: a stage-1 policy's normalized return per
clip under four episode settings, all with the protocol's randomization (friction U(0.9, 2.0), torque limits
U(16, 20) N m, pushes):

* ``protocol``: the evaluation protocol (start at the clip's first grounded frame, run to the clip's end,
  deterministic actions);
* ``stochastic``: the same episodes with the training's Gaussian action noise;
* ``random_start``: deterministic, each episode starting at a uniformly drawn clip time (as training resets do)
  and capped at the training's episode limit (``max_episode_steps``);
* ``random_start_stochastic``: the training's own episodes (random start, the cap, the action noise).

The normalized return is Σ_t r_t / (r_max · T_possible), T_possible the steps to the clip's end or the cap, so
the four are on one scale. Writes a JSON and prints a per-gait-class table.

``--failure-map N`` instead starts N deterministic episodes per clip at evenly spaced clip times (k / N of its
span, capped at the training's episode limit) and lists the clip times at which they fell: where in each clip
the policy fails, whatever its start (benchmarks/RESULTS.md E32).

  python benchmarks/train_eval_gap.py runs/long_s1/run --episodes 4 --json benchmarks/results/train_eval_gap.json
  python benchmarks/train_eval_gap.py runs/long_s1/run --failure-map 12 --json benchmarks/results/failure_map.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SETTINGS = ("protocol", "stochastic", "random_start", "random_start_stochastic")


def make_gap_rollout(env, nets, num_steps: int):
  """Jitted ``(params, normalizer, clip_ids [B], start_times [B], caps [B], stochastic, key) ->
  (normalized_return [B], finished [B], length [B])``."""
  import jax  # noqa: PLC0415
  import jax.numpy as jnp  # noqa: PLC0415

  from vqloco import networks  # noqa: PLC0415
  from vqloco.training import evaluate  # noqa: PLC0415

  def run(params, normalizer, clip_ids, start_times, caps, stochastic, key):
    b = clip_ids.shape[0]
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(b))
    state = jax.vmap(lambda k, c, t: evaluate.reset_to(env, k, c, t))(keys, clip_ids, start_times)
    possible = jnp.minimum(state.episode.clip_steps, caps).astype(jnp.float32)

    def step(carry, i):
      state, alive, total, length, finished, key = carry
      key, noise_key = jax.random.split(key)
      obs = networks.make_observation(state.obs, nets.observation_sizes[0])
      out = nets.apply(params, normalizer, obs)
      noise = jax.random.normal(noise_key, out.mean.shape)
      action = out.mean + jnp.where(stochastic, 1.0, 0.0) * out.std * noise
      nxt = jax.vmap(env.step)(state, action)
      r = nxt.metrics["reward/imitation"] / env.config.reward.max_reward
      live = alive.astype(jnp.float32)
      total = total + live * r
      length = length + live
      ended = alive & (nxt.done > 0)
      capped = alive & ~ended & (length >= caps)
      finished = finished | (ended & (nxt.truncation > 0)) | capped
      alive = alive & ~ended & ~capped
      return (nxt, alive, total, length, finished, key), None

    init = (state, jnp.ones(b, bool), jnp.zeros(b), jnp.zeros(b), jnp.zeros(b, bool), key)
    (_, _, total, length, finished, _), _ = jax.lax.scan(step, init, jnp.arange(num_steps))
    return total / possible, finished, length

  return jax.jit(run)


def start_spans(library, clip_ids: np.ndarray, dt: float) -> np.ndarray:
  """[B] the span the training's resets draw start times from, s, for each of ``clip_ids``
  (vqloco.envs.sampler.start_span)."""
  from vqloco.envs import sampler as sampler_lib  # noqa: PLC0415

  ids = np.asarray(clip_ids)
  return np.asarray(sampler_lib.start_span(np.asarray(library.duration)[ids], np.asarray(library.loop)[ids], dt))


def main(argv=None) -> int:
  p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
  p.add_argument("run_dir", type=Path)
  p.add_argument("--step", type=int, default=None)
  p.add_argument("--episodes", type=int, default=4, help="episodes per clip and setting")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--json", type=Path, default=None)
  p.add_argument("--failure-map", type=int, default=0, metavar="N",
                 help="N evenly spaced deterministic starts per clip; report the clip times of the falls")
  args = p.parse_args(argv)
  sys.path.insert(0, str(REPO))
  import jax  # noqa: PLC0415
  import jax.numpy as jnp  # noqa: PLC0415

  from vqloco.training import evaluate, policy_io  # noqa: PLC0415

  policy = policy_io.load_policy(args.run_dir, args.step)
  physics = policy_io.make_physics(policy.run.env)
  library = policy_io.make_library(policy_io.read_run_clips(args.run_dir), physics.robot)
  config = evaluate.protocol_config(policy.run.env)
  env = evaluate.make_eval_env(library, config, True, physics)
  cap = int(policy.run.env.max_episode_steps)
  horizon = int(env.config.max_episode_steps)
  if args.failure_map:
    return failure_map(args, policy, library, env, cap)
  rollout = make_gap_rollout(env, policy.nets, horizon)
  clip_ids = np.repeat(np.arange(library.num_clips), args.episodes)
  rng = np.random.default_rng(args.seed)
  random_times = rng.uniform(0.0, 1.0, clip_ids.shape) * start_spans(library, clip_ids, env.dt)
  classes = [evaluate.clip_gait_class(library, c, env.dt) for c in range(library.num_clips)]
  results = {}
  for name in SETTINGS:
    rand = name.startswith("random_start")
    times = random_times if rand else evaluate.clip_start_times(library)[clip_ids]  # the protocol's starts
    caps = np.full(clip_ids.shape, cap if rand else horizon, np.float32)
    nr, fin, length = rollout(policy.params, policy.normalizer, jnp.asarray(clip_ids, jnp.int32),
                              jnp.asarray(times, jnp.float32), jnp.asarray(caps), "stochastic" in name,
                              jax.random.PRNGKey(args.seed))
    nr, fin = np.asarray(nr), np.asarray(fin)
    per_clip = {library.names[c]: {"gait_class": classes[c],
                                   "normalized_return": float(nr[clip_ids == c].mean()),
                                   "finished": float(fin[clip_ids == c].mean())}
                for c in range(library.num_clips)}
    by_class = {}
    for g in dict.fromkeys(classes):
      rows = [v for v in per_clip.values() if v["gait_class"] == g]
      by_class[g] = {k: float(np.mean([r[k] for r in rows])) for k in ("normalized_return", "finished")}
    results[name] = {"all": float(np.mean([v["normalized_return"] for v in per_clip.values()])),
                     "by_class": by_class, "per_clip": per_clip}
  out = {"run_dir": str(args.run_dir), "step": policy.step, "episodes": args.episodes,
         "training_episode_cap_steps": cap, "settings": results}
  if args.json:
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
  gaits = list(results["protocol"]["by_class"])
  print(f"step {policy.step}, {args.episodes} episodes per clip, protocol randomization")
  print("| setting | all | " + " | ".join(gaits) + " |")
  print("| --- | ---: | " + " | ".join("---:" for _ in gaits) + " |")
  for name, r in results.items():
    cells = " | ".join(f"{r['by_class'][g]['normalized_return']:.3f} ({r['by_class'][g]['finished']:.0%})"
                       for g in gaits)
    print(f"| {name} | {r['all']:.3f} | {cells} |")
  return 0


def failure_map(args, policy, library, env, cap: int) -> int:
  """The ``--failure-map`` mode (module docstring)."""
  import jax  # noqa: PLC0415
  import jax.numpy as jnp  # noqa: PLC0415

  from vqloco.training import evaluate  # noqa: PLC0415

  n = args.failure_map
  rollout = make_gap_rollout(env, policy.nets, cap)
  clip_ids = np.repeat(np.arange(library.num_clips), n)
  starts = np.tile(np.arange(n), library.num_clips) / n * start_spans(library, clip_ids, env.dt)
  nr, fin, length = rollout(policy.params, policy.normalizer, jnp.asarray(clip_ids, jnp.int32),
                            jnp.asarray(starts, jnp.float32), jnp.full(clip_ids.shape, float(cap), jnp.float32),
                            False, jax.random.PRNGKey(args.seed))
  nr, fin, length = np.asarray(nr), np.asarray(fin), np.asarray(length)
  clips = {}
  print(f"step {policy.step}: {n} starts per clip, deterministic, protocol randomization, cap {cap} steps")
  for c, name in enumerate(library.names):
    m = clip_ids == c
    falls = sorted(round(float(t + k * env.dt), 2) for t, k, f in zip(starts[m], length[m], fin[m]) if not f)
    clips[name] = {"gait_class": evaluate.clip_gait_class(library, c, env.dt),
                   "duration_s": float(library.duration[c]), "starts_s": [round(float(t), 2) for t in starts[m]],
                   "normalized_return": [round(float(x), 3) for x in nr[m]], "finished": float(fin[m].mean()),
                   "fall_times_s": falls}
    print(f"{name:26s} {library.duration[c]:5.1f} s  R {nr[m].mean():.2f}  finished {fin[m].mean():.2f}  "
          f"falls at {falls}")
  if args.json:
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"run_dir": str(args.run_dir), "step": policy.step, "starts_per_clip": n,
                                     "cap_steps": cap, "clips": clips}, indent=2) + "\n")
  return 0


if __name__ == "__main__":
  raise SystemExit(main())
