"""Inference latency of an exported policy per control step, on one CPU core: ONNX Runtime, NumPy, JAX.

The process pins itself to one core (``os.sched_setaffinity``) and limits BLAS and ONNX Runtime to one
thread, as a robot's control computer would run the policy. For each export directory it times, at batch 1
(one robot; ``--repeats`` steps after ``--warmup``):

* ``onnxruntime``: ``policy.onnx`` through ONNX Runtime (one intra-op thread);
* ``numpy``: the NumPy forward (vqloco.deploy.forward);
* ``numpy_step``: a whole control step of the robot program (vqloco.deploy.controller: proprio state and
  history, task input, forward, PD targets) on the NumPy forward;
* ``jax``: the training stack's jitted JAX policy (for comparison; not a deployment path).

Prints median / p99 milliseconds and writes ``--json``. The goal is <= 1 ms per step.

  python benchmarks/inference_latency.py EXPORT_DIR [EXPORT_DIR ...] --json benchmarks/results/inference_latency.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
  os.environ.setdefault(_var, "1")  # before NumPy loads its BLAS

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import vqloco  # noqa: E402,F401
from vqloco.deploy import load_exported  # noqa: E402
from vqloco.deploy.controller import Controller, Measurement, command_task, clip_task  # noqa: E402


def time_calls(fn, warmup: int, repeats: int) -> dict[str, float]:
  """Median, p99 and mean wall time of ``fn()`` in ms."""
  for _ in range(warmup):
    fn()
  times = np.empty(repeats)
  for i in range(repeats):
    start = time.perf_counter()
    fn()
    times[i] = time.perf_counter() - start
  return {"median_ms": float(np.median(times) * 1e3), "p99_ms": float(np.percentile(times, 99) * 1e3),
          "mean_ms": float(np.mean(times) * 1e3)}


def measurement(spec) -> Measurement:
  """One robot standing at the default pose."""
  q = np.asarray(spec.sections["default_pose"]["joint_angles"])[None]
  return Measurement(q=q, qd=np.zeros((1, 12)), root_pos=np.array([[0.0, 0.0, 0.32]]),
                     root_quat=np.array([[1.0, 0.0, 0.0, 0.0]]), body_ang_vel=np.zeros((1, 3)),
                     lin_vel=np.zeros((1, 3)))


def bench_export(directory: Path, warmup: int, repeats: int) -> dict:
  numpy_export = load_exported(directory, "numpy")
  onnx_export = load_exported(directory, "onnx", threads=1)
  spec = numpy_export.spec
  rng = np.random.default_rng(0)
  weights = numpy_export.policy.weights
  obs = (weights["obs_mean"] + weights["obs_std"] * rng.standard_normal(spec.observation_size))[None]
  obs = obs.astype(np.float32)
  m = measurement(spec)
  controller = Controller(numpy_export, 1)
  controller.reset(m)
  if spec.stage == 1:
    clip = numpy_export.reference[numpy_export.reference.names[0]]
    task = lambda: clip_task([clip], 10, m)  # noqa: E731
  else:
    task = lambda: command_task(np.array([[0.0, 1.0, 0.3]]), m)  # noqa: E731
  rows = {"onnxruntime": time_calls(lambda: onnx_export.policy(obs), warmup, repeats),
          "numpy": time_calls(lambda: numpy_export.policy(obs), warmup, repeats),
          "numpy_step": time_calls(lambda: controller.step(m, task()), warmup, repeats)}
  from vqloco.export import export as export_lib  # noqa: PLC0415  (JAX only for the comparison)

  run_dir = Path(spec.sections["source"]["run_dir"])
  if (run_dir / "config.json").is_file():
    jax_fn = export_lib.jax_forward(*export_lib.load_run_policy(run_dir))
    rows["jax"] = time_calls(lambda: jax_fn(obs), warmup, repeats)
  network = spec.sections["network"]
  return {"export_dir": str(directory), "stage": spec.stage, "inputs": spec.observation_size,
          "num_codes": network["num_codes"], "latent_size": network["latent_size"],
          "layer_widths": [int(weights[f"encoder.{i}.bias"].shape[0]) for i in range(10) if f"encoder.{i}.bias" in weights],
          "latency": rows}


def main(argv=None) -> dict:
  parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  parser.add_argument("export_dirs", nargs="+", type=Path)
  parser.add_argument("--warmup", type=int, default=200)
  parser.add_argument("--repeats", type=int, default=2000)
  parser.add_argument("--core", type=int, default=0, help="the CPU core to pin to")
  parser.add_argument("--json", type=Path, default=None)
  args = parser.parse_args(argv)
  if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {args.core})
  results = [bench_export(d, args.warmup, args.repeats) for d in args.export_dirs]
  for r in results:
    print(f"{r['export_dir']} (stage {r['stage']}, {r['inputs']} inputs, K={r['num_codes']}, layers {r['layer_widths']}):")
    for name, t in r["latency"].items():
      print(f"  {name:12s} median {t['median_ms']:.3f} ms, p99 {t['p99_ms']:.3f} ms")
  payload = {"meta": {"cpu": platform.processor() or platform.machine(), "cores_used": 1,
                      "load_average": os.getloadavg(), "repeats": args.repeats}, "results": results}
  if args.json:
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(payload, indent=2) + "\n")
  return payload


if __name__ == "__main__":
  main()
