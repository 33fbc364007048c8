"""Several processes on one JAX run: ``vqloco launch``, the failure of one process, and stage-1 training on
2 processes x 1 device against 1 process x 2 forced devices (vqloco.distributed, vqloco.launch)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from vqloco import cli, distributed, launch
from vqloco.training import checkpoint
from vqloco.training import metrics_log

ROOT = Path(__file__).resolve().parent.parent
CHILD = Path(__file__).resolve().parent / "multiprocess_child.py"
STOP_WITHIN_S = 60.0  # the bound on how long the others may run on after one process dies
CLIPS = "builtin:stand,walk_straight"
TINY = ["num_envs=4", "unroll_length=4", "num_minibatches=1", "update_epochs=1", "checkpoint_every=2",
        "latent_size=4", "num_codes=8", "encoder_hidden=16", "decoder_hidden=16", "value_hidden=16"]
ITERATIONS = 3


def _env(**extra: str) -> dict[str, str]:
  env = {k: v for k, v in os.environ.items() if k not in distributed.VARS and k != "XLA_FLAGS"}
  env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
  return {**env, **extra}


def _gloo_available() -> str | None:
  """Why two local processes cannot run a Gloo collective here, or None when they can."""
  code = ("import jax; jax.config.update('jax_cpu_collectives_implementation', 'gloo'); "
          "from jax._src.lib import _jax; "
          "assert hasattr(_jax, 'make_gloo_tcp_collectives'), 'jaxlib has no Gloo'")
  result = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, timeout=120)
  return None if result.returncode == 0 else (result.stderr.strip().splitlines() or ["?"])[-1]


@pytest.fixture(scope="module")
def gloo():
  reason = _gloo_available()
  if reason is not None:
    pytest.skip(f"Gloo CPU collectives unavailable in this jaxlib ({reason}): multi-process runs cannot be tested")


# ------------------------------------------------------------------------------------------- settings


def test_settings_from_env_reads_all_three_variables_or_none():
  assert distributed.settings_from_env({}) is None
  settings = distributed.settings_from_env({distributed.COORDINATOR_VAR: "10.0.0.1:1234",
                                            distributed.NUM_PROCESSES_VAR: "8", distributed.PROCESS_ID_VAR: "7"})
  assert settings == distributed.DistributedSettings("10.0.0.1:1234", 8, 7)


@pytest.mark.parametrize("environ, message", [
    ({distributed.COORDINATOR_VAR: "127.0.0.1:1234"}, "VQLOCO_NUM_PROCESSES, VQLOCO_PROCESS_ID missing"),
    ({distributed.COORDINATOR_VAR: "127.0.0.1", distributed.NUM_PROCESSES_VAR: "2",
      distributed.PROCESS_ID_VAR: "0"}, "VQLOCO_COORDINATOR: expected host:port"),
    ({distributed.COORDINATOR_VAR: "h:1", distributed.NUM_PROCESSES_VAR: "two",
      distributed.PROCESS_ID_VAR: "0"}, "VQLOCO_NUM_PROCESSES: expected an integer"),
    ({distributed.COORDINATOR_VAR: "h:1", distributed.NUM_PROCESSES_VAR: "2",
      distributed.PROCESS_ID_VAR: "2"}, r"VQLOCO_PROCESS_ID: expected an integer in \[0, 2\)"),
])
def test_bad_settings_are_one_clear_error(environ, message):
  with pytest.raises(ValueError, match=message):
    distributed.settings_from_env(environ)


def test_child_environments_number_the_processes():
  envs = launch.child_environments(3, 4567, base={"KEEP": "1"})
  assert [e[distributed.PROCESS_ID_VAR] for e in envs] == ["0", "1", "2"]
  assert {e[distributed.COORDINATOR_VAR] for e in envs} == {"127.0.0.1:4567"}
  assert all(e["KEEP"] == "1" and e[distributed.NUM_PROCESSES_VAR] == "3" for e in envs)
  with pytest.raises(ValueError, match="--processes: expected an integer >= 1"):
    launch.child_environments(0, 4567)


def test_core_shares_are_equal_disjoint_and_none_when_too_few():
  assert launch.core_shares(2, [0, 1]) == [[0], [1]]
  assert launch.core_shares(2, [4, 0, 1, 2, 3]) == [[0, 1], [2, 3]]  # sorted, the remainder left out
  assert launch.core_shares(3, [0, 1]) is None


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="pinning needs Linux and at least 2 CPUs")
def test_launched_processes_run_on_their_own_cores_unless_told_not_to():
  import io  # noqa: PLC0415

  cpus = sorted(os.sched_getaffinity(0))
  argv = [sys.executable, "-c", "import os; print(sorted(os.sched_getaffinity(0)))"]
  seen = {}
  for pin in (True, False):
    out = io.BytesIO()
    assert launch.launch([argv] * 2, launch.child_environments(2, launch.free_port()), stdout=out,
                         stderr=io.BytesIO(), pin=pin) == 0
    seen[pin] = sorted(out.getvalue().decode().splitlines())
  shares = launch.core_shares(2, cpus)
  assert seen[True] == sorted([f"[0] {shares[0]}", f"[1] {shares[1]}"])
  assert seen[False] == [f"[0] {cpus}", f"[1] {cpus}"]


def test_launch_without_a_command_is_a_clear_error(capsys):
  assert cli.main(["launch", "--processes", "2"]) == 2
  err = capsys.readouterr().err.strip()
  assert err.startswith("vqloco launch: error: expected the command to run after '--'") and "\n" not in err


# ----------------------------------------------------------------------------------- launch and failure


def _start_launcher(tmp_path: Path) -> subprocess.Popen:
  """The launcher (vqloco.launch.launch) of 2 processes of tests/multiprocess_child.py, in its own process;
  its stderr goes to ``tmp_path/stderr.txt`` (JAX's start-up lines would fill a pipe nobody reads)."""
  code = ("import sys; from vqloco import launch; "
          f"argv = [sys.executable, {str(CHILD)!r}]; "
          "sys.exit(launch.launch([argv] * 2, launch.child_environments(2, launch.free_port())))")
  with open(tmp_path / "stderr.txt", "w") as stderr:
    return subprocess.Popen([sys.executable, "-c", code], env=_env(), cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=stderr, text=True)


def _alive(pid: int) -> bool:
  try:
    os.kill(pid, 0)
  except ProcessLookupError:
    return False
  try:  # a zombie waiting for its parent counts as gone
    return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
  except OSError:
    return False


def test_launched_processes_share_one_run_and_a_dead_one_stops_the_other(gloo, tmp_path):
  launcher = _start_launcher(tmp_path)
  pids, deadline = {}, time.monotonic() + 240
  try:
    while len(pids) < 2 and time.monotonic() < deadline:
      line = launcher.stdout.readline()
      if not line:
        break
      if " ready " in line:  # "[i] ready PID SUM"
        prefix, _, pid, total = line.split()
        pids[int(prefix.strip("[]"))] = int(pid)
        assert float(total) == 1.0  # process ids 0 + 1 summed over the global mesh: one run, not two
    assert sorted(pids) == [0, 1], (tmp_path / "stderr.txt").read_text()[-3000:]
    os.kill(pids[1], signal.SIGKILL)
    killed_at = time.monotonic()
    status = launcher.wait(timeout=STOP_WITHIN_S + 30)
    took = time.monotonic() - killed_at
  finally:
    if launcher.poll() is None:
      launcher.kill()
  errors = [line for line in (tmp_path / "stderr.txt").read_text().splitlines() if line.startswith("vqloco launch:")]
  assert status == 128 + signal.SIGKILL and took < STOP_WITHIN_S, (status, took)
  assert errors == [f"vqloco launch: error: process 1 of 2 (pid {pids[1]}) exited with signal SIGKILL; "
                    "stopping the 1 still running"]
  assert not _alive(pids[0])  # blocked in a collective with a dead peer: the launcher stopped it


# ------------------------------------------------------------- the stage-1 iteration on the toy env

TOY = Path(__file__).resolve().parent / "multiprocess_toy_run.py"
TOY_ITERATIONS = 4


def _toy(run: Path, iterations: int, *flags: str, processes: int = 1, timeout: float = 600) -> str:
  """tests/multiprocess_toy_run.py: 1 process x 2 forced devices, or ``processes`` launched x 1 device."""
  argv = [sys.executable, str(TOY), str(run), str(iterations), *flags]
  if processes == 1:
    env = _env(XLA_FLAGS="--xla_force_host_platform_device_count=2 "
                         "--xla_cpu_enable_concurrency_optimized_scheduler=false")
    result = subprocess.run(argv, env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
  else:
    code = ("import sys; from vqloco import launch; "
            f"sys.exit(launch.launch([{argv!r}] * {processes}, launch.child_environments({processes}, "
            "launch.free_port())))")
    result = subprocess.run([sys.executable, "-c", code], env=_env(), cwd=ROOT, capture_output=True, text=True,
                            timeout=timeout)
  assert result.returncode == 0, result.stderr[-3000:]
  return result.stdout


@pytest.fixture(scope="module")
def toy_runs(gloo, tmp_path_factory):
  root = tmp_path_factory.mktemp("toy")
  one, two = root / "one", root / "two"
  out_one = _toy(one, TOY_ITERATIONS)
  out_two = _toy(two, TOY_ITERATIONS, processes=2)
  return one, two, out_one, out_two


def _params(run: Path, step: int | None = None) -> list[np.ndarray]:
  state, _ = checkpoint.load_checkpoint(run, step)
  return [np.asarray(x) for x in jax.tree.leaves(state["learner"]["params"])]


def test_toy_two_processes_match_two_devices_of_one_process(toy_runs):
  one, two, out_one, out_two = toy_runs
  assert "done process 0 of 1, 2 devices, iterations 4" in out_one
  assert "[0] done process 0 of 2, 2 devices" in out_two and "[1] done process 1 of 2, 2 devices" in out_two
  assert checkpoint.all_steps(one) == checkpoint.all_steps(two) == [2, 4]
  for x, y in zip(_params(one), _params(two), strict=True):
    np.testing.assert_allclose(y, x, atol=1e-5, rtol=0)
  moved = max(float(np.max(np.abs(a - b))) for a, b in zip(_params(two, 2), _params(two)))
  assert moved > 1e-3  # two iterations changed the parameters: the comparison is not of untrained nets
  state_one, _ = checkpoint.load_checkpoint(one)
  state_two, _ = checkpoint.load_checkpoint(two)
  for x, y in zip(jax.tree.leaves(state_one["env_state"]), jax.tree.leaves(state_two["env_state"]), strict=True):
    np.testing.assert_allclose(np.asarray(y), np.asarray(x), atol=1e-5, rtol=0)  # both processes' env shards
  np.testing.assert_array_equal(metrics_log.read_metrics(two)["step"], [1, 2, 3, 4])  # process 0 logged once


@pytest.mark.slow  # two more launches; the MJX test below resumes too
def test_toy_two_process_run_resumes_from_its_checkpoint(toy_runs, tmp_path):
  _, two, _, _ = toy_runs
  run = tmp_path / "resumed"
  _toy(run, 2, processes=2)
  _toy(run, TOY_ITERATIONS, "--resume", processes=2)
  assert checkpoint.all_steps(run) == [2, 4]
  for x, y in zip(_params(two), _params(run), strict=True):
    np.testing.assert_array_equal(y, x)  # the resumed run equals the uninterrupted one


def test_sigint_to_the_launcher_stops_every_process_after_the_same_iteration(gloo, tmp_path):
  run = tmp_path / "stopped"
  argv = [sys.executable, str(TOY), str(run), "100000"]
  code = ("import sys; from vqloco import launch; "
          f"sys.exit(launch.launch([{argv!r}] * 2, launch.child_environments(2, launch.free_port())))")
  with open(tmp_path / "stderr.txt", "w") as stderr:
    launcher = subprocess.Popen([sys.executable, "-c", code], env=_env(), cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=stderr, text=True)
  try:
    deadline = time.monotonic() + 300
    while not ((run / "checkpoints").is_dir() and checkpoint.all_steps(run)):  # training is under way
      assert launcher.poll() is None and time.monotonic() < deadline, (tmp_path / "stderr.txt").read_text()[-3000:]
      time.sleep(0.5)
    launcher.send_signal(signal.SIGINT)
    out, _ = launcher.communicate(timeout=STOP_WITHIN_S)
  finally:
    if launcher.poll() is None:
      launcher.kill()
  assert launcher.returncode == 0, (tmp_path / "stderr.txt").read_text()[-3000:]
  done = sorted(line.split("] ", 1)[1] for line in out.splitlines() if "done process" in line)
  assert len(done) == 2 and all(line.endswith("stopped by SIGINT") for line in done), done
  iterations = {line.split("iterations ")[1].split(",")[0] for line in done}
  assert len(iterations) == 1  # both processes stopped after the same iteration
  last = int(iterations.pop())
  assert checkpoint.latest_step(run) == last > 2  # and saved it together
  assert metrics_log.read_metrics(run)["step"][-1] == last


# ------------------------------------------------------------------------------------ stage-1 training


def _train_argv(out: Path, *extra: str) -> list[str]:
  return (["train-imitation", "--out", str(out), "--clips", CLIPS, "--eval-every", "0", *extra]
          + sum((["--set", s] for s in TINY), []))


def _run(argv: list[str], timeout: float = 1500) -> subprocess.CompletedProcess:
  result = subprocess.run([sys.executable, "-m", "vqloco.cli", *argv], env=_env(), capture_output=True,
                          text=True, timeout=timeout)
  assert result.returncode == 0, result.stderr[-3000:]
  return result


@pytest.fixture(scope="module")
def stage1_runs(gloo, tmp_path_factory):
  """The tiny stage-1 config for ITERATIONS iterations as 1 process x 2 forced CPU devices and as 2 launched
  processes x 1 device."""
  root = tmp_path_factory.mktemp("multiprocess")
  one, two = root / "one_process", root / "two_processes"
  _run(["--cpu-devices", "2", *_train_argv(one, "--iterations", str(ITERATIONS))])
  launched = _run(["launch", "--processes", "2", "--", *_train_argv(two, "--iterations", str(ITERATIONS))])
  return one, two, launched


@pytest.mark.slow
def test_two_processes_train_the_same_parameters_as_two_devices_of_one(stage1_runs):
  one, two, launched = stage1_runs
  assert checkpoint.all_steps(one) == checkpoint.all_steps(two) == [2, ITERATIONS]
  state_one, _ = checkpoint.load_checkpoint(one)
  state_two, _ = checkpoint.load_checkpoint(two)
  params_one, params_two = state_one["learner"]["params"], state_two["learner"]["params"]
  assert jax.tree.structure(params_one) == jax.tree.structure(params_two)
  moved = 0.0
  for x, y in zip(jax.tree.leaves(params_one), jax.tree.leaves(params_two)):
    np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-5, rtol=0)
  fresh, _ = checkpoint.load_checkpoint(one, 2)  # training moved the parameters between the checkpoints
  for x, y in zip(jax.tree.leaves(fresh["learner"]["params"]), jax.tree.leaves(params_one)):
    moved = max(moved, float(np.max(np.abs(np.asarray(x) - np.asarray(y)))))
  assert moved > 1e-4
  # Both processes' env shards were saved into one global state of all 4 envs.
  for x, y in zip(jax.tree.leaves(state_one["env_state"]), jax.tree.leaves(state_two["env_state"])):
    assert np.shape(x) == np.shape(y)
  assert np.shape(state_two["episode_return"]) == (4,)
  # Only process 0 wrote the logs: one row per iteration.
  np.testing.assert_array_equal(metrics_log.read_metrics(two)["step"], np.arange(1, ITERATIONS + 1))
  assert "[0] " in launched.stdout + launched.stderr and "[1] " in launched.stdout + launched.stderr


@pytest.mark.slow
def test_a_killed_multiprocess_run_stops_and_resumes_from_its_checkpoint(stage1_runs, tmp_path):
  one, two, _ = stage1_runs
  run = tmp_path / "killed"
  argv = [sys.executable, "-m", "vqloco.cli", "launch", "--processes", "2", "--",
          *_train_argv(run, "--iterations", "1000")]
  with open(tmp_path / "stderr.txt", "w") as stderr:
    launcher = subprocess.Popen(argv, env=_env(), stdout=subprocess.DEVNULL, stderr=stderr, text=True)
  try:
    deadline = time.monotonic() + 1200
    while not ((run / "checkpoints").is_dir() and checkpoint.all_steps(run)):  # the first checkpoint is there
      assert launcher.poll() is None and time.monotonic() < deadline, (tmp_path / "stderr.txt").read_text()[-3000:]
      time.sleep(1.0)
    children = subprocess.run(["pgrep", "-P", str(launcher.pid)], capture_output=True, text=True).stdout.split()
    assert len(children) == 2
    os.kill(int(children[1]), signal.SIGKILL)
    killed_at = time.monotonic()
    status = launcher.wait(timeout=STOP_WITHIN_S + 30)
    took = time.monotonic() - killed_at
  finally:
    if launcher.poll() is None:
      launcher.kill()
  assert status != 0 and took < STOP_WITHIN_S, (status, took)
  assert "vqloco launch: error: process 1 of 2" in (tmp_path / "stderr.txt").read_text()
  saved = checkpoint.latest_step(run)
  assert saved is not None and saved >= 2
  _run(["launch", "--processes", "2", "--", *_train_argv(run, "--iterations", str(saved + 1), "--resume")])
  assert checkpoint.latest_step(run) == saved + 1
  np.testing.assert_array_equal(metrics_log.read_metrics(run)["step"], np.arange(1, saved + 2))
