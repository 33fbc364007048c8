"""Can the simulated Max do the reference jumps at all? The actuators' static lift bound against what the
reference jumps demand, and the jump clips tracked by the PD-tracking teacher (the kickstarting oracle: PD
targets = the reference joint angles 0.03 s ahead) against a trained policy.

Both run through the same evaluation rollout (vqloco.training.evaluate.make_rollout) on the nominal MJCF floor
with randomization off, one episode per jump clip, under the run's PD law at several torque limits (the
MJCF actuators clip at their ctrlrange, +-20 N m) and PD stiffnesses. Prints, per setting and policy, the
mean normalized return, the jump apex error (mean |simulated peak - reference apex| over the apexes the
episode lived through) and the fraction of apexes reached; ``--json`` writes them.

  python benchmarks/jump_oracle.py runs/long_s1/run --json benchmarks/results/jump_oracle.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import vqloco  # noqa: E402,F401  (XLA flags, compile cache)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from vqloco.training import evaluate, policy_io  # noqa: E402


class TeacherPolicy:
  """Network stand-in for evaluate.make_rollout: the env's PD-tracking teacher as the mean action, code 0."""

  def __init__(self, env, nets):
    self.env, self.observation_sizes, self.num_codes = env, nets.observation_sizes, 1

  def apply(self, params, normalizer, obs):
    action = self.env.teacher_action(obs.proprio, obs.future)
    return SimpleNamespace(mean=action, quantized=SimpleNamespace(index=jnp.zeros(action.shape[:-1], jnp.int32)))


def jump_rows(rows, library, dt):
  jumps = [c for c in range(library.num_clips) if evaluate.clip_jump_apex_steps(library, c, dt)]
  chosen = [rows[c] for c in jumps]
  errors = [r["jump_apex_error_m"] for r in chosen if np.isfinite(r.get("jump_apex_error_m", np.nan))]
  return {"clips": [library.names[c] for c in jumps],
          "normalized_return": float(np.mean([r["normalized_return"] for r in chosen])),
          "jump_apex_error_m": float(np.mean(errors)) if errors else None,
          "jump_apexes_reached": float(np.mean([r.get("jump_apexes_reached", 0.0) for r in chosen]))}


def static_lift_bound(torque_limit: float) -> dict:
  """The largest vertical ground force the four feet can push with at the home pose (each leg's force is
  capped by its most loaded joint: tau = J_z^T F <= the limit) and the upward acceleration it gives the
  whole robot, m/s^2."""
  import mujoco  # noqa: PLC0415

  from vqloco import robots  # noqa: PLC0415

  robot = robots.MAX
  model = mujoco.MjModel.from_xml_path(str(Path(__file__).resolve().parent.parent / "assets" / "scene.xml"))
  data = mujoco.MjData(model)
  mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, robot.home_key))
  mujoco.mj_forward(model, data)
  mass, force = float(np.sum(model.body_mass)), 0.0
  for leg in robot.legs:
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacGeom(model, data, jac, None,
                      mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, robot.foot_pattern.format(leg=leg)))
    lever = np.abs(jac[2, 6:])
    force += torque_limit / float(lever.max())
  return {"torque_limit": torque_limit, "mass_kg": mass, "max_vertical_force_n": force,
          "max_upward_accel_m_s2": force / mass - 9.81}


def reference_demands(clips) -> list[dict]:
  """Per jump clip: stance and apex root height, the peak upward root velocity and the peak upward root
  acceleration (0.1 s mean) of the reference."""
  out = []
  for clip in clips:
    z = np.asarray(clip.root_pos)[:, 2]
    vz = np.gradient(z) * clip.fps
    window = max(1, int(round(0.1 * clip.fps)))
    az = np.convolve(np.gradient(vz) * clip.fps, np.ones(window) / window, mode="same")
    out.append({"clip": clip.name, "stance_z_m": float(np.median(z)), "apex_z_m": float(z.max()),
                "peak_vz_m_s": float(vz.max()), "peak_accel_m_s2": float(az.max())})
  return out


def main() -> None:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("run_dir", help="a stage-1 run (its clips, env and latest checkpoint)")
  parser.add_argument("--torque-limits", type=float, nargs="+", default=[16.0, 18.0, 20.0])
  parser.add_argument("--kp", type=float, nargs="+", default=None, help="PD stiffnesses (default: the run's)")
  parser.add_argument("--json", default=None)
  args = parser.parse_args()
  policy = policy_io.load_policy(args.run_dir)
  clips = policy_io.read_run_clips(Path(args.run_dir))
  library = policy_io.make_env(clips, policy.run.env).library
  dt = policy.run.env.pd.control_dt
  jumps = [c for c in range(library.num_clips) if evaluate.clip_jump_apex_steps(library, c, dt)]
  library = policy_io.make_env([clips[c] for c in jumps], policy.run.env).library  # the jump clips alone
  print(f"{len(jumps)} jump clips: {library.names}", flush=True)
  bounds = [static_lift_bound(limit) for limit in args.torque_limits]
  demands = reference_demands([clips[c] for c in jumps])
  for row in bounds + demands:
    print(json.dumps(row), flush=True)
  results = []
  for kp in args.kp or [policy.run.env.pd.kp]:
    for limit in args.torque_limits:
      pd = dataclasses.replace(policy.run.env.pd, torque_limit=limit, kp=kp)
      config = dataclasses.replace(policy.run.env, pd=pd)
      env = evaluate.make_eval_env(library, config, randomization=False)
      clip_ids = np.arange(library.num_clips)
      for name, nets, params, normalizer in (("teacher", TeacherPolicy(env, policy.nets), None, None),
                                             (f"policy {policy.step}", policy.nets, policy.params,
                                              policy.normalizer)):
        rollout = evaluate.make_rollout(env, nets, env.config.max_episode_steps)
        evaluator = evaluate.Evaluator(env=env, clip_ids=clip_ids, rollout=rollout)
        rows = evaluator(params, normalizer)
        row = {"policy": name, "kp": kp, "torque_limit": limit, **jump_rows(rows, library, env.dt)}
        results.append(row)
        print(json.dumps({k: v for k, v in row.items() if k != "clips"}), flush=True)
        jax.clear_caches()
  if args.json:
    Path(args.json).write_text(json.dumps({"static_lift_bound": bounds, "reference": demands,
                                           "rollouts": results}, indent=2) + "\n")


if __name__ == "__main__":
  main()
