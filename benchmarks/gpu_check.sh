#!/usr/bin/env bash
# The GPU check, in one device call of <= 8 minutes (device tool: `run`):
#   here: bash benchmarks/gpu_wheels.sh; then run(command="bash benchmarks/gpu_check.sh", carry=[".whl"],
#   timeout_s=540)
# Steps, each under its own time cap and all under one deadline (TOTAL_S, default 480 s), so a step that
# hangs or fails costs only its cap and the JSON still comes back:
#   1. setup: vqloco importable with the machine's CUDA build of jax (benchmarks/gpu_env.sh);
#   2. the fast tests that need no long compile (the PPO core on its toy env, runtime, CLI parsing, networks);
#   3. env throughput (benchmarks/env_step.py) at 1,024 / 4,096 / 8,192 envs, with native MuJoCo beside it;
#   4. training throughput (benchmarks/train_throughput.py, stage1_cpu with minibatches of 1,024 samples as
#      on the CPU) at 4,096 envs, then 1,024 and 8,192 while time is left;
#   5. a 3-minute stage-1 run (train-imitation --config stage1_cpu, 4,096 envs; compile included).
# Writes $OUT/gpu_check.json (GPU model, per step: status, seconds, and the numbers) plus each step's JSON and
# log. Copy the numbers into benchmarks/RESULTS.md ("GPU"), with the ratio to the CPU rows there.
set -uo pipefail
cd "$(dirname "$0")/.."
OUT="${OUT:?set OUT to the folder the results go to}"
TOTAL_S="${TOTAL_S:-480}"
RUN_NUM_ENVS="${RUN_NUM_ENVS:-4096}"
T0=$(date +%s)
mkdir -p "$OUT/logs"
STEPS_FILE="$OUT/steps.jsonl"
: > "$STEPS_FILE"

left() { echo $(( TOTAL_S - ($(date +%s) - T0) )); }

# step NAME CAP_S MIN_S COMMAND...: runs COMMAND under timeout min(CAP_S, time left - 5) when at least MIN_S
# seconds are left, else records it as skipped; appends {"name", "status", "seconds", "rc"} to steps.jsonl.
step() {
  local name=$1 cap=$2 min=$3; shift 3
  local budget; budget=$(( $(left) - 5 ))
  (( budget > cap )) && budget=$cap
  if (( budget < min )); then
    echo "{\"name\": \"$name\", \"status\": \"skipped (time)\", \"seconds\": 0, \"rc\": null}" >> "$STEPS_FILE"
    echo "== $name: skipped, $(left) s left"
    return 0
  fi
  echo "== $name (cap ${budget} s)"
  local t; t=$(date +%s)
  timeout --kill-after=5 "$budget" "$@" > "$OUT/logs/$name.log" 2>&1
  local rc=$?
  local status=ok
  (( rc == 124 || rc == 137 )) && status="timed out"
  (( rc != 0 && rc != 124 && rc != 137 )) && status=failed
  echo "{\"name\": \"$name\", \"status\": \"$status\", \"seconds\": $(( $(date +%s) - t )), \"rc\": $rc}" >> "$STEPS_FILE"
  tail -n 4 "$OUT/logs/$name.log"
  return 0
}

# 1. setup (a failure here ends the check: nothing else can run)
# shellcheck disable=SC1091
if ! . benchmarks/gpu_env.sh > "$OUT/logs/setup.log" 2>&1; then
  cat "$OUT/logs/setup.log"
  echo "{\"name\": \"setup\", \"status\": \"failed\", \"seconds\": $(( $(date +%s) - T0 )), \"rc\": 1}" >> "$STEPS_FILE"
else
  cat "$OUT/logs/setup.log"
  echo "{\"name\": \"setup\", \"status\": \"ok\", \"seconds\": $(( $(date +%s) - T0 )), \"rc\": 0}" >> "$STEPS_FILE"

  # 2. fast tests
  step tests 60 20 python3 -m pytest -q -x -p no:cacheprovider tests/test_runtime.py tests/training/test_ppo_loop.py \
    tests/networks tests/learning tests/test_multiprocess.py -k "not two_devices_match and not toy and not launched"

  # 3. env throughput
  step env_throughput 75 30 python3 benchmarks/env_step.py --batch 1024 4096 8192 --steps 50 --repeats 3 \
    --json "$OUT/env_throughput.json"

  # 4. training throughput, 4,096 envs first; minibatches of 1,024 samples (num_envs * 32 / 1,024)
  for envs in 4096 1024 8192; do
    step "train_throughput_$envs" 100 45 python3 benchmarks/train_throughput.py --config stage1_cpu \
      --set num_envs=$envs --set num_minibatches=$(( envs * 32 / 1024 )) --rounds 2 --calls 2 \
      --json "$OUT/train_throughput_$envs.json"
    if (( envs == 4096 )); then
      # 5. the 3-minute stage-1 run comes before the other batch sizes (its compile is cached by step 4)
      rm -rf /tmp/gpu_check_run
      step stage1_run 200 120 python3 -m vqloco.cli train-imitation --config stage1_cpu --out /tmp/gpu_check_run \
        --set num_envs="$RUN_NUM_ENVS" --set num_minibatches=$(( RUN_NUM_ENVS * 32 / 1024 )) \
        --set checkpoint_every=1000 --eval-every 0 --minutes 2.5
    fi
  done
fi

python3 - "$OUT" "$T0" <<'EOF'
import json, subprocess, sys, time
from pathlib import Path
out, t0 = Path(sys.argv[1]), float(sys.argv[2])
try:
  gpu = subprocess.run(["nvidia-smi", "--query-gpu=name,memory.total,driver_version", "--format=csv,noheader"],
                       capture_output=True, text=True).stdout.strip()
except OSError as err:
  gpu = f"nvidia-smi failed: {err}"
report = {"gpu": gpu, "steps": [json.loads(line) for line in (out / "steps.jsonl").read_text().splitlines()]}
for name in ["env_throughput"] + [f"train_throughput_{n}" for n in (1024, 4096, 8192)]:
  path = out / f"{name}.json"
  if path.exists():
    report[name] = json.loads(path.read_text())
run = Path("/tmp/gpu_check_run")
if (run / "metrics.csv").exists():
  try:
    from vqloco.training import metrics_log
    m = metrics_log.read_metrics(run)
    rates = sorted(r for r in m["train/env_steps_per_s"] if r == r)
    report["stage1_run"] = {"iterations": int(m["step"][-1]), "env_steps": float(m["train/env_steps"][-1]),
                            "median_env_steps_per_s": rates[len(rates) // 2] if rates else None,
                            "last_episode_return": float(m["train/episode_return"][-1])}
  except Exception as err:  # the check reports what it could read
    report["stage1_run"] = {"error": f"{type(err).__name__}: {err}"}
report["wall_s"] = time.time() - t0
(out / "gpu_check.json").write_text(json.dumps(report, indent=2) + "\n")
print(json.dumps({k: v for k, v in report.items() if not k.startswith(("env_", "train_"))}, indent=2))
EOF
