"""``vqloco export RUN_DIR|pretrained:NAME --out DIR``: a trained policy as files a robot program can run.

Writes into ``DIR`` (vqloco.deploy reads them without JAX):

* ``policy.onnx``: the whole policy in one graph (normaliser, encoder, code choice, codebook gather,
  decoder; vqloco.export.graph), opset 17, input ``obs`` [batch, N], outputs ``action`` [batch, 12], ``code``;
* ``policy.npz``: the same arrays for the NumPy forward (vqloco.deploy.forward);
* ``policy.json``: observation layout, action meaning, joints, PD law, rates, default pose
  (vqloco.deploy.spec), and the export's own agreement check: NumPy and ONNX Runtime against the JAX
  policy on observations drawn from the run's normaliser statistics;
* ``reference.npz`` (stage 1): the run's clips sampled at the control rate (vqloco.deploy.reference).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from vqloco import fileio, networks, paths
from vqloco import robot as robot_lib
from vqloco.deploy import OnnxPolicy, forward, layout
from vqloco.deploy import spec as spec_lib
from vqloco.export import graph, weights as weights_lib

KIND_STAGE1, KIND_STAGE2 = "imitation", "gait_activation"
EXPORT_FILES = (spec_lib.SPEC_FILE, spec_lib.ONNX_FILE, spec_lib.WEIGHTS_FILE, spec_lib.REFERENCE_FILE)
CHECK_SAMPLES = 256


def resolve_target(target: str | Path, stage: int = 1) -> Path:
  """The run directory of ``target``: a path, or ``pretrained:NAME`` (the ``stage`` policy of a skill set
  shipped with vqloco, vqloco.paths.resolve_run_dir).

  Raises:
    FileNotFoundError: no such run directory, or no shipped policy of that name and stage.
  """
  text = str(target)
  if text.startswith(paths.PRETRAINED_PREFIX):
    return paths.resolve_run_dir(text, stage=f"stage{stage}")
  path = Path(text)
  if not path.is_dir():
    raise FileNotFoundError(f"run directory not found: {path}")
  return path


def run_kind(run_dir: Path) -> str:
  """``imitation`` (stage 1) or ``gait_activation`` (stage 2), from the run's config.json."""
  from vqloco.training import checkpoint  # noqa: PLC0415

  return str(checkpoint.read_run_config(run_dir).get("kind", KIND_STAGE1))


def load_run_policy(run_dir: Path) -> tuple[str, Any]:
  """(kind, the loaded JAX policy) of a run directory."""
  kind = run_kind(run_dir)
  if kind == KIND_STAGE2:
    from vqloco.training import gait  # noqa: PLC0415

    return kind, gait.load_gait_policy(run_dir)
  if kind != KIND_STAGE1:
    raise ValueError(f"{run_dir}/config.json: kind {kind!r} is neither a stage-1 nor a stage-2 run")
  from vqloco.training import policy_io  # noqa: PLC0415

  return kind, policy_io.load_policy(run_dir)


def jax_forward(kind: str, policy: Any) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
  """``fn(obs [B, N]) -> (action [B, 12], code [B])`` of the JAX policy on the exported input layout
  (deterministic: the nearest code in stage 1, the most likely code in stage 2)."""
  p, _, c = policy.nets.observation_sizes

  def run(obs):
    obs = jnp.asarray(obs, jnp.float32)
    critic = jnp.zeros(obs.shape[:-1] + (c,), jnp.float32)
    if kind == KIND_STAGE2:
      from vqloco.networks import context  # noqa: PLC0415

      action, code = policy.act(context.GaitObservation(obs[..., :p], obs[..., p:], critic), deterministic=True)
    else:
      action, code = policy.act(networks.Observation(obs[..., :p], obs[..., p:], critic))
    return np.asarray(action), np.asarray(code)

  return run


def policy_arrays(kind: str, policy: Any, where: str) -> tuple[dict[str, np.ndarray], str, str]:
  """(policy.npz arrays, selection, activation); ValueError for a network the exporter cannot express."""
  weights_lib.check_proprio_size(policy.nets.observation_sizes[0], where)
  if kind == KIND_STAGE2:
    activation, decoder_activation = policy.nets.kwargs["activation"], policy.nets.stage1.kwargs["activation"]
    arrays, selection = weights_lib.stage2_arrays(policy), "argmax_logits"
  else:
    offsets = policy.run.env.future_offsets_s
    expected = len(offsets) * layout.FUTURE_TARGET_SIZE
    if policy.nets.observation_sizes[1] != expected:
      raise ValueError(f"{where}: its networks take {policy.nets.observation_sizes[1]} future values, "
                       f"{len(offsets)} future offsets describe {expected}")
    activation = decoder_activation = policy.nets.kwargs["activation"]
    arrays, selection = weights_lib.stage1_arrays(policy), "nearest_code"
  if activation != decoder_activation or activation not in forward.ACTIVATIONS:
    raise ValueError(f"{where}: encoder activation {activation!r} and decoder activation {decoder_activation!r}: "
                     f"the exporter needs one of {sorted(forward.ACTIVATIONS)} for both")
  return arrays, selection, activation


def make_spec(kind: str, policy: Any, run_dir: Path, arrays: dict[str, np.ndarray], selection: str,
              activation: str, source: str | None = None) -> spec_lib.PolicySpec:
  """The policy.json of a loaded policy (vqloco.deploy.spec); ``source`` is the run it records
  (default: ``run_dir`` resolved; ``pretrained:NAME`` for a shipped skill, valid on any install)."""
  env = policy.run.env
  robot = robot_lib.make_robot(spec=env.robot)
  sign = robot.spec.source_joint_sign
  dt = float(env.pd.control_dt)
  stage = 2 if kind == KIND_STAGE2 else 1
  slices = layout.stage2_layout() if stage == 2 else layout.stage1_layout(env.future_offsets_s)
  size = int(arrays["obs_mean"].shape[0])
  space = robot_lib.ActionSpace(env.action_space).value
  home = robot.home_joint_angles.astype(float).tolist()
  sections: dict[str, Any] = {
      "onnx": {"file": spec_lib.ONNX_FILE, "opset": spec_lib.ONNX_OPSET,
               "input": {"name": spec_lib.ONNX_INPUT, "shape": ["batch", size], "dtype": "float32"},
               "outputs": [{"name": "action", "shape": ["batch", robot.spec.num_joints], "dtype": "float32"},
                           {"name": "code", "shape": ["batch"], "dtype": "int64"}]},
      "weights": spec_lib.WEIGHTS_FILE,
      "observation": {"size": size, "dtype": "float32", "quaternions": "(w, x, y, z)",
                      "world_frame": "z up, floor at z = 0 (the mocap frame in stage 1)",
                      "heading_frame": "the robot's yaw-only frame: x forward along its facing, y left, z up"},
      "action": {"size": robot.spec.num_joints, "space": space, "scale": float(env.action_scale),
                 "prior_gain": float(env.action_prior_gain), "home_joint_angles": home,
                 "units": "rad/s" if space == "delta_qdot" else "rad",
                 "pd_targets": spec_lib.PD_TARGETS[space],
                 "trained_latency_steps": int(env.randomization.max_latency_steps)},
      "joints": {"names": list(robot.spec.joint_names), "actuators": list(robot.spec.actuator_names),
                 "axes": "hip about +x, thigh and knee about +y (the MJCF's)",
                 "sign_to_max_urdf": None if sign is None else robot.spec.per_joint(sign).tolist(),
                 "range": robot.joint_range.astype(float).tolist(),
                 "velocity_limit": robot.joint_velocity_limit.astype(float).tolist()},
      "pd": {"kp": float(env.pd.kp), "kd": float(env.pd.kd), "torque_limit": float(env.pd.torque_limit),
             "torque_limit_range": list(env.randomization.torque_limit_range), "law": spec_lib.PD_LAW},
      "rates": {"control_hz": 1.0 / dt, "control_dt": dt, "training_physics_dt": robot.physics_dt,
                "training_substeps": robot.substeps(dt), "pd_rate": "every physics (motor) step"},
      "default_pose": {"qpos": robot.home_qpos.astype(float).tolist(), "joint_angles": home,
                       "root_height": robot.home_height},
      "network": {"selection": selection, "activation": activation,
                  "num_codes": int(arrays["codebook"].shape[0]), "latent_size": int(arrays["codebook"].shape[1]),
                  "proprio_size": layout.PROPRIO_SIZE},
      "source": {"kind": kind, "run_dir": source or str(Path(run_dir).resolve()), "step": int(policy.step)},
  }
  if stage == 1:
    sections["stage1"] = {"future_offsets_s": list(env.future_offsets_s), "reference_file": spec_lib.REFERENCE_FILE,
                          "clips": list(policy.run.clip_names)}
  else:
    from vqloco.envs import gait_activation  # noqa: PLC0415

    sections["stage2"] = {"target_heights": list(gait_activation.TARGET_HEIGHTS),
                          "height_classes": list(gait_activation.HEIGHT_CLASS_NAMES),
                          "sit_height_threshold": float(env.termination.sit_height_threshold),
                          "command": "(direction rad, world frame; speed m/s; height m)"}
    sections["source"]["stage1_run_dir"] = str(policy.run.stage1.get("run_dir", ""))
  return spec_lib.PolicySpec(stage=stage, observation=slices, sections=sections)


def reference_arrays(policy: Any, run_dir: Path) -> dict[str, np.ndarray]:
  """The reference.npz arrays of a stage-1 run (vqloco.deploy.reference), sampled with the env's sampler."""
  from vqloco.motion.sampling import sample_reference  # noqa: PLC0415
  from vqloco.training import evaluate, imitation  # noqa: PLC0415

  env = policy.run.env
  dt = float(env.pd.control_dt)
  library = imitation.make_library(imitation.read_run_clips(run_dir), robot_lib.make_robot(spec=env.robot))
  steps = evaluate.clip_steps(library, dt)
  offsets = np.asarray((0.0,) + tuple(env.future_offsets_s), np.float32)
  sample = jax.jit(sample_reference)
  out = {"names": np.asarray(library.names), "steps": steps.astype(np.int64),
         "loop": np.asarray(library.loop), "control_dt": np.asarray(dt), "offsets_s": offsets}
  for i, count in enumerate(steps):
    times = (np.arange(int(count) + 1, dtype=np.float32) * np.float32(dt))[:, None] + offsets
    ref = jax.device_get(sample(library, jnp.full(times.shape, i, jnp.int32), jnp.asarray(times)))
    for name in ("root_pos", "root_quat", "joint_pos"):
      out[f"clip{i}.{name}"] = np.asarray(getattr(ref, name), np.float32)
    for name in ("joint_vel", "root_lin_vel", "root_ang_vel", "gait"):
      out[f"clip{i}.{name}"] = np.asarray(getattr(ref, name))[:, 0]
  return out


def check_agreement(reference_fn: Callable, candidates: dict[str, Callable], obs: np.ndarray) -> dict[str, Any]:
  """Max |action − JAX action| and the fraction of equal codes of each candidate forward on ``obs``."""
  action, code = reference_fn(obs)
  out: dict[str, Any] = {"samples": int(obs.shape[0])}
  for name, fn in candidates.items():
    got_action, got_code = fn(obs)
    out[f"{name}_max_abs_action_error"] = float(np.max(np.abs(got_action - action)))
    out[f"{name}_code_agreement"] = float(np.mean(got_code == code))
  return out


def _prepare_out_dir(out_dir: Path) -> None:
  if out_dir.exists() and not out_dir.is_dir():
    raise ValueError(f"--out {out_dir} is a file, expected a folder")
  if out_dir.is_dir():
    others = sorted(p.name for p in out_dir.iterdir() if p.name not in EXPORT_FILES)
    if others:
      raise ValueError(f"--out {out_dir} holds other files {others[:5]}; give a new or empty folder")
  out_dir.mkdir(parents=True, exist_ok=True)


def export_policy(target: str | Path, out_dir: str | Path, check_samples: int = CHECK_SAMPLES,
                  stage: int = 1) -> dict[str, Any]:
  """Exports ``target`` (a run directory, or ``pretrained:NAME`` whose ``stage`` policy is taken) into
  ``out_dir`` (module docstring).

  Returns:
    ``{"out_dir", "stage", "files", "check": {...}}``.

  Raises:
    FileNotFoundError: unknown run or missing run files.
    ValueError: ``out_dir`` holds other files, or a run the exporter cannot express (its message names
      what).
  """
  run_dir, out_dir = resolve_target(target, stage), Path(out_dir)
  kind, policy = load_run_policy(run_dir)
  arrays, selection, activation = policy_arrays(kind, policy, str(run_dir))
  shipped = str(target) if str(target).startswith(paths.PRETRAINED_PREFIX) else None
  spec = make_spec(kind, policy, run_dir, arrays, selection, activation, source=shipped)
  _prepare_out_dir(out_dir)
  model = graph.build_onnx_model(arrays, selection, activation,
                                 doc=f"vqloco stage-{spec.stage} policy of {run_dir}; inputs in policy.json")
  with fileio.atomic_writer(out_dir / spec_lib.ONNX_FILE, "wb") as f:
    f.write(model.SerializeToString())
  fileio.savez_atomic(out_dir / spec_lib.WEIGHTS_FILE, **arrays)
  files = [spec_lib.ONNX_FILE, spec_lib.WEIGHTS_FILE, spec_lib.SPEC_FILE]
  if spec.stage == 1:
    fileio.savez_atomic(out_dir / spec_lib.REFERENCE_FILE, **reference_arrays(policy, run_dir))
    files.append(spec_lib.REFERENCE_FILE)
  rng = np.random.default_rng(0)
  obs = (arrays["obs_mean"] + arrays["obs_std"] * rng.standard_normal((check_samples, spec.observation_size)))
  check = check_agreement(jax_forward(kind, policy), {
      "numpy": forward.NumpyPolicy(arrays, selection, activation),
      "onnxruntime": OnnxPolicy(out_dir / spec_lib.ONNX_FILE)}, obs.astype(np.float32))
  sections = {**spec.sections, "export_check": check}
  spec = spec_lib.PolicySpec(stage=spec.stage, observation=spec.observation, sections=sections)
  fileio.write_text_atomic(out_dir / spec_lib.SPEC_FILE, json.dumps(spec.to_dict(), indent=2) + "\n")
  return {"out_dir": str(out_dir), "stage": spec.stage, "files": files, "check": check,
          "run_dir": str(run_dir), "step": int(policy.step)}
