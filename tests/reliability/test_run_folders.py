"""Run folders in states a command does not expect, bad output paths and out-of-range arguments, across
every command that reads or writes a run: each fails before any rollout, and no file of a run changes."""

from __future__ import annotations

import json
import shutil

import jax
import numpy as np
import pytest

from tests.reliability.conftest import expect_error
from tests.training import gait_helpers
from vqloco.training import checkpoint

RUNS = "run folders"
OUTPUTS = "output paths"
ARGS = "arguments and configs"
STAGE1_SETS = sum((["--set", s] for s in gait_helpers.STAGE1_TINY), [])
GAIT_SETS = sum((["--set", s] for s in gait_helpers.GAIT_TINY), [])


def _copy(run, tmp_path, name="copy"):
  dest = tmp_path / name
  shutil.copytree(run, dest)
  return dest


def _train1(out, *extra):
  return ["train-imitation", "--out", out, "--clips", gait_helpers.STAGE1_CLIPS, "--iterations", "3", *STAGE1_SETS,
          *extra]


def _train2(stage1, demos, out, *extra):
  return ["train-gait", "--stage1", stage1, "--demos", demos, "--out", out, "--iterations", "5", *GAIT_SETS, *extra]


# --------------------------------------------------------------------------------- train-imitation


def test_train_imitation_resume_needs_a_run(tmp_path, capsys):
  expect_error(_train1(tmp_path / "gone", "--resume"), capsys, RUNS,
               r"--resume: run directory .*gone does not exist, so there is nothing to resume",
               absent=tmp_path / "gone")
  (tmp_path / "empty").mkdir()
  expect_error(_train1(tmp_path / "empty", "--resume"), capsys, RUNS, r"holds no run \(no config.json\)",
               unchanged=tmp_path / "empty")


def test_train_imitation_never_restarts_over_a_run_without_its_config(stage1_run, tmp_path, capsys):
  run = _copy(stage1_run, tmp_path)
  (run / "config.json").unlink()
  expect_error(_train1(run, "--resume"), capsys, RUNS,
               r"holds \['checkpoints', 'metrics.csv', 'summary.json', 'tb'\] but no config.json", unchanged=run)
  expect_error(_train1(run), capsys, RUNS, r"holds \['checkpoints', 'metrics.csv', 'summary.json', 'tb'\] of an "
               "earlier run but no config.json; choose a fresh --out", unchanged=run)


def test_train_imitation_refuses_a_fresh_start_over_a_run(stage1_run, tmp_path, capsys):
  run = _copy(stage1_run, tmp_path)
  expect_error(_train1(run), capsys, RUNS, r"already holds a run: pass --resume", unchanged=run)
  only_metrics = tmp_path / "metrics_only"
  only_metrics.mkdir()
  shutil.copy(stage1_run / "metrics.csv", only_metrics)
  expect_error(_train1(only_metrics), capsys, RUNS, r"holds \['metrics.csv'\] of an earlier run",
               unchanged=only_metrics)


def test_train_imitation_resume_refuses_a_mismatch(stage1_run, stage2_run, tmp_path, capsys):
  run = _copy(stage1_run, tmp_path)
  expect_error(_train1(run, "--resume", "--set", "seed=5"), capsys, RUNS, r"config differs in \['train.seed'\]",
               unchanged=run)
  expect_error(["train-imitation", "--out", run, "--resume", "--clips", "builtin:stand"], capsys, RUNS,
               r"trained on clips", unchanged=run)
  gait = _copy(stage2_run, tmp_path, "gait")
  expect_error(["train-imitation", "--out", gait, "--resume"], capsys, RUNS,
               r"cannot resume .*gait: it holds a stage-2 \(train-gait\) run, and train-imitation continues "
               r"stage-1 runs",
               unchanged=gait)
  broken = _copy(stage1_run, tmp_path, "broken")
  (broken / "config.json").write_text("{\"format\": 1,")
  expect_error(["train-imitation", "--out", broken, "--resume"], capsys, RUNS, r"config.json is not readable JSON",
               unchanged=broken)


def test_train_imitation_refuses_unusable_out_paths(tmp_path, capsys):
  (tmp_path / "file").write_text("x")
  expect_error(_train1(tmp_path / "file"), capsys, OUTPUTS, r"run directory .*file is a file; expected a folder")
  expect_error(_train1(tmp_path / "file" / "run"), capsys, OUTPUTS, r"is a file, so no folder can be made there")
  expect_error(_train1("/sys/vqloco_run"), capsys, OUTPUTS, r"cannot write in /sys")


def test_a_config_the_devices_cannot_split_writes_nothing(tmp_path, capsys):
  run = tmp_path / "run"
  too_many = jax.device_count() + 1
  expect_error(_train1(run, "--set", f"ppo.num_devices={too_many}"), capsys, ARGS,
               rf"ppo.num_devices={too_many} but only {jax.device_count()} devices exist", absent=run)


CONFIG_CASES = [
    ("missing_file", lambda t: ["--config", t / "nope.toml"], r"config file not found"),
    ("bad_toml", lambda t: ["--config", _write(t / "c.toml", "seed = = 1")], r"not valid TOML"),
    ("bad_json", lambda t: ["--config", _write(t / "c.json", "{\"seed\": }")], r"not valid JSON"),
    ("json_list", lambda t: ["--config", _write(t / "c.json", "[1, 2]")], r"expected an object of config sections"),
    ("config_is_a_folder", lambda t: ["--config", t], r"config file .* is a directory; expected a .toml or .json"),
    ("config_binary", lambda t: ["--config", _write_bytes(t / "c.toml", bytes(range(256)))], r"not valid TOML"),
    ("unknown_key", lambda t: ["--set", "bogus=1"], r"unknown config key 'bogus'"),
    ("wrong_type", lambda t: ["--set", "num_envs=many"], r"ppo.num_envs: expected an integer"),
    ("negative_envs", lambda t: ["--set", "num_envs=-4"], r"ppo.num_envs: expected an integer >= 1"),
    ("minibatches_split", lambda t: ["--set", "num_minibatches=3"], r"ppo.num_minibatches"),
    ("set_without_value", lambda t: ["--set", "seed"], r"override 'seed': expected the form key=value"),
    ("unknown_env_key", lambda t: ["--set", "env.no_such=1"], r"unknown config key env.no_such"),
    ("iterations_zero", lambda t: ["--iterations", "0"], r"iterations must be an int >= 1"),
    ("minutes_zero", lambda t: ["--minutes", "0"], r"minutes must be > 0"),
    ("minutes_negative", lambda t: ["--minutes", "-3"], r"minutes must be > 0"),
    ("eval_every_negative", lambda t: ["--eval-every", "-1"], r"eval_every must be >= 0"),
    ("clips_no_match", lambda t: ["--clips", "builtin:nothing_*"], r"matches no built-in clip"),
    ("clips_twice", lambda t: ["--clips", "builtin:stand", "builtin:stand"], r"names must be unique"),
    ("clips_missing_file", lambda t: ["--clips", t / "none.npz"], r"no such motion file"),
    ("unknown_bundled_config", lambda t: ["--config", "stage9_gpu"],
     r"config file not found: stage9_gpu \(bundled configs: stage1_cpu, stage2_cpu\)"),
    ("cpu_devices_zero", lambda t: ["--cpu-devices", "0"], r"cpu devices: expected an integer >= 1"),
]


def _write(path, text):
  path.write_text(text)
  return path


def _write_bytes(path, data):
  path.write_bytes(data)
  return path


@pytest.mark.parametrize("name, args, message", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_train_imitation_refuses_a_bad_config_before_writing(tmp_path, capsys, name, args, message):
  run = tmp_path / "run"
  extra = args(tmp_path)
  global_args = extra[:2] if extra[:1] == ["--cpu-devices"] else []
  extra = extra[len(global_args):]
  argv = [*global_args, "train-imitation", "--out", run, *STAGE1_SETS, *extra]
  if "--iterations" not in extra and "--minutes" not in extra:
    argv += ["--iterations", "1"]
  expect_error(argv, capsys, ARGS, message, absent=run)


USAGE_CASES = [
    ("minutes_and_iterations", ["train-imitation", "--out", "x", "--minutes", "1", "--iterations", "2"],
     r"argument --iterations: not allowed with argument --minutes"),
    ("unknown_command", ["fly"], r"invalid choice: 'fly'"),
    ("no_command", [], r"the following arguments are required: command"),
    ("unknown_option", ["motions", "info", "builtin", "--colour"], r"unrecognized arguments: --colour"),
    ("iterations_text", ["train-imitation", "--out", "x", "--iterations", "ten"], r"invalid int value: 'ten'"),
    ("bad_randomization", ["evaluate-imitation", "r", "--json", "j.json", "--randomization", "maybe"],
     r"invalid choice: 'maybe'"),
    ("bad_format", ["retarget", "a.txt", "--out", "b.npz", "--format", "bvh"], r"invalid choice: 'bvh'"),
]


@pytest.mark.parametrize("name, argv, message", USAGE_CASES, ids=[c[0] for c in USAGE_CASES])
def test_usage_errors_are_one_line(capsys, name, argv, message):
  expect_error(argv, capsys, ARGS, message)


def test_cpu_devices_after_jax_started_is_one_line(capsys):
  jax.devices()  # the backend is up in this process
  expect_error(["--cpu-devices", "2", "motions", "info", "builtin"], capsys, ARGS,
               r"set_cpu_devices: JAX's backend is already initialised")


# ------------------------------------------------------------------------------------------ train-gait


def test_train_gait_refuses_a_bad_stage1_run(stage1_run, stage2_run, demos_file, tmp_path, capsys):
  out = tmp_path / "gait"
  expect_error(_train2(tmp_path / "gone", demos_file, out), capsys, RUNS, r"--stage1 .*gone does not exist",
               absent=out)
  expect_error(_train2(stage2_run, demos_file, out), capsys, RUNS,
               r"is a stage-2 \(train-gait\) run; expected a stage-1 \(train-imitation\) run", absent=out)
  untrained = _copy(stage1_run, tmp_path, "untrained")
  shutil.rmtree(untrained / "checkpoints")
  expect_error(_train2(untrained, demos_file, out), capsys, RUNS, r"has no complete checkpoint yet", absent=out)
  broken = _copy(stage1_run, tmp_path, "broken")
  (broken / "config.json").write_text("not json")
  expect_error(_train2(broken, demos_file, out), capsys, RUNS, r"config.json is not readable JSON", absent=out)
  expect_error(_train2(demos_file, demos_file, out), capsys, RUNS, r"--stage1 .* is a file", absent=out)


def _demos_without(demos_file, tmp_path, *keys):
  with np.load(demos_file) as data:
    arrays = {k: data[k] for k in data.files if k not in keys}
  path = tmp_path / f"demos_without_{'_'.join(keys)}.npz"
  np.savez(path, **arrays)
  return path


def test_train_gait_refuses_bad_demos_before_writing(stage1_run, demos_file, tmp_path, capsys):
  out = tmp_path / "gait"
  cases = [(tmp_path / "none.npz", r"demos file not found")]
  (tmp_path / "empty.npz").write_bytes(b"")
  cases.append((tmp_path / "empty.npz", r"is empty \(0 bytes\)"))
  (tmp_path / "cut.npz").write_bytes(demos_file.read_bytes()[:2000])
  cases.append((tmp_path / "cut.npz", r"truncated or damaged"))
  (tmp_path / "text.npz").write_text("proprio,action\n")
  cases.append((tmp_path / "text.npz", r"no zip signature"))
  cases.append((_demos_without(demos_file, tmp_path, "action"), r"missing array\(s\) \['action'\]"))
  with np.load(demos_file) as data:
    arrays = {k: data[k] for k in data.files}
  np.savez(tmp_path / "narrow.npz", **{**arrays, "proprio": arrays["proprio"][:, :-2]})
  cases.append((tmp_path / "narrow.npz", r"'proprio' has \d+ columns, the networks expect \d+"))
  np.savez(tmp_path / "nan.npz", **{**arrays, "action": arrays["action"] * np.nan})
  cases.append((tmp_path / "nan.npz", r"hold non-finite values"))
  for demos, message in cases:
    expect_error(_train2(stage1_run, demos, out), capsys, RUNS, message, absent=out)
  no_codes = _demos_without(demos_file, tmp_path, "code", "context")
  expect_error(_train2(stage1_run, no_codes, out, "--set", "ppo.teacher_coef=1"), capsys, RUNS,
               r"has no 'code' / 'context' arrays; re-record it", absent=out)


def test_train_gait_refuses_bad_run_folders(stage1_run, stage2_run, demos_file, tmp_path, capsys):
  expect_error(_train2(stage1_run, demos_file, tmp_path / "gone", "--resume"), capsys, RUNS,
               r"nothing to resume", absent=tmp_path / "gone")
  gait = _copy(stage2_run, tmp_path, "gait")
  expect_error(_train2(stage1_run, demos_file, gait), capsys, RUNS, r"already holds a run", unchanged=gait)
  stage1 = _copy(stage1_run, tmp_path, "stage1_as_out")
  expect_error(_train2(stage1_run, demos_file, stage1, "--resume"), capsys, RUNS,
               r"it holds a stage-1 \(train-imitation\) run, and train-gait continues stage-2 runs", unchanged=stage1)
  too_many = jax.device_count() + 1
  expect_error(_train2(stage1_run, demos_file, tmp_path / "new", "--set", f"ppo.num_devices={too_many}"), capsys,
               ARGS, rf"only {jax.device_count()} devices exist", absent=tmp_path / "new")
  expect_error(_train2(stage1_run, demos_file, tmp_path / "new", "--set", "amp.bogus=1"), capsys, ARGS,
               r"unknown gait config key 'amp.bogus'", absent=tmp_path / "new")


# --------------------------------------------------------------------- evaluate, render, record-demos


def test_evaluate_imitation_refuses_before_working(stage1_run, stage2_run, tmp_path, capsys):
  (tmp_path / "file").write_text("x")
  run = _copy(stage1_run, tmp_path, "run")
  cases = [
      ([tmp_path / "gone", "--json", tmp_path / "e.json"], RUNS, r"run directory .*gone does not exist"),
      ([stage2_run, "--json", tmp_path / "e.json"], RUNS, r"is a stage-2 \(train-gait\) run; expected a stage-1"),
      ([run, "--json", tmp_path], OUTPUTS, r"evaluation JSON .* is a directory; expected a file path"),
      ([run, "--json", "/sys/e.json"], OUTPUTS, r"cannot write in /sys"),
      ([run, "--json", tmp_path / "e.txt"], OUTPUTS, r"expected a file name ending in .json"),
      ([run, "--json", tmp_path / "file" / "e.json"], OUTPUTS, r"is a file, so no folder can be made"),
      ([run, "--json", tmp_path / "e.json", "--episodes", "0"], ARGS, r"episodes must be an int in \[1, 1000\]"),
      ([run, "--json", tmp_path / "e.json", "--clips", "builtin:nothing"], ARGS, r"matches no built-in clip"),
      ([run, "--json", tmp_path / "e.json", "--clips", tmp_path / "none.txt"], ARGS, r"no such motion file"),
  ]
  for args, category, message in cases:
    expect_error(["evaluate-imitation", *args], capsys, category, message, unchanged=run, absent=tmp_path / "e.json")
  untrained = _copy(stage1_run, tmp_path, "untrained")
  shutil.rmtree(untrained / "checkpoints")
  expect_error(["evaluate-imitation", untrained, "--json", tmp_path / "e.json"], capsys, RUNS,
               r"has no complete checkpoint yet")


def test_render_refuses_before_working(stage1_run, tmp_path, capsys):
  base = ["--clip", "stand", "--out", tmp_path / "v.mp4"]
  cases = [
      (["render", tmp_path / "gone", *base], RUNS, r"does not exist"),
      (["render", stage1_run, "--clip", "moonwalk", "--out", tmp_path / "v.mp4"], ARGS,
       r"has no clip 'moonwalk'; its clips are \['stand', 'walk_straight'\]"),
      (["render", stage1_run, "--clip", "stand", "--out", tmp_path], OUTPUTS, r"video .* is a directory"),
      (["render", stage1_run, "--clip", "stand", "--out", tmp_path / "v.avi"], OUTPUTS, r"ending in .mp4 or .gif"),
      (["render", stage1_run, "--clip", "stand", "--out", "/sys/v.mp4"], OUTPUTS, r"cannot write in /sys"),
      (["render", stage1_run, *base, "--seconds", "0"], ARGS, r"seconds must be > 0"),
      (["render", stage1_run, *base, "--seconds", "nan"], ARGS, r"seconds must be > 0 \(and finite\), got nan"),
      (["render", stage1_run, *base, "--width", "0"], ARGS, r"width must be an int in \[16, 4096\] pixels"),
      (["render", stage1_run, *base, "--height", "100000"], ARGS, r"height must be an int in \[16, 4096\]"),
  ]
  for argv, category, message in cases:
    expect_error(argv, capsys, category, message, absent=tmp_path / "v.mp4")


def test_record_demos_refuses_before_working(stage1_run, stage2_run, tmp_path, capsys):
  out = tmp_path / "d.npz"
  cases = [
      ([tmp_path / "gone", "--out", out], RUNS, r"stage-1 run .*gone does not exist"),
      ([stage2_run, "--out", out], RUNS, r"is a stage-2 \(train-gait\) run"),
      ([stage1_run, "--out", tmp_path], OUTPUTS, r"demos file .* is a directory"),
      ([stage1_run, "--out", "/sys/d.npz"], OUTPUTS, r"cannot write in /sys"),
      ([stage1_run, "--out", out, "--seconds-per-clip", "0"], ARGS, r"needs seconds_per_clip > 0"),
      ([stage1_run, "--out", out, "--seconds-per-clip", "inf"], ARGS, r"needs seconds_per_clip > 0"),
      ([stage1_run, "--out", out, "--starts-per-clip", "0"], ARGS, r"starts_per_clip >= 1"),
      ([stage1_run, "--out", out, "--seconds-per-clip", "1e9"], ARGS,
       r"would roll out 60,000,000,000 steps .* more than the 2,000,000"),
  ]
  for args, category, message in cases:
    expect_error(["record-demos", *args], capsys, category, message, absent=out, unchanged=stage1_run)


# ----------------------------------------------------------------- evaluate-gait, stick, compare-gait


def test_evaluate_gait_and_stick_refuse_before_working(stage1_run, stage2_run, tmp_path, capsys):
  (tmp_path / "file").write_text("x")
  json_out = tmp_path / "e.json"
  cases = [
      (["evaluate-gait", tmp_path / "gone", "--json", json_out], RUNS, r"does not exist"),
      (["evaluate-gait", stage1_run, "--json", json_out], RUNS, r"is a stage-1 \(train-imitation\) run; expected a "
       r"stage-2 \(train-gait\) run"),
      (["evaluate-gait", stage2_run, "--json", tmp_path], OUTPUTS, r"is a directory"),
      (["evaluate-gait", stage2_run, "--json", json_out, "--out-dir", tmp_path / "file"], OUTPUTS,
       r"output folder .*file is a file; expected a folder"),
      (["evaluate-gait", stage2_run, "--json", json_out, "--seconds", "0"], ARGS, r"GaitEvalConfig needs"),
      (["evaluate-gait", stage2_run, "--json", json_out, "--seconds", "-2"], ARGS, r"GaitEvalConfig needs"),
      (["stick", tmp_path / "gone", "--path", "square", "--out", tmp_path / "o"], RUNS, r"does not exist"),
      (["stick", stage1_run, "--path", "square", "--out", tmp_path / "o"], RUNS, r"is a stage-1"),
      (["stick", stage2_run, "--path", "square", "--out", tmp_path / "file"], OUTPUTS, r"is a file; expected a folder"),
      (["stick", stage2_run, "--path", "square", "--out", "/sys/stick"], OUTPUTS, r"cannot write in /sys"),
  ]
  for argv, category, message in cases:
    expect_error(argv, capsys, category, message, unchanged=stage2_run, absent=json_out)


def test_compare_gait_refuses_bad_inputs_and_outputs(tmp_path, capsys):
  grid = {"grid": [{"speed": 0.5, "direction_deg": 0.0, "reward": 0.4}]}
  good = _write(tmp_path / "a.json", json.dumps(grid))
  cases = [
      ([tmp_path / "gone.json", "--out", tmp_path / "f.png"], r"evaluate-gait JSON not found"),
      ([_write(tmp_path / "bad.json", "{"), "--out", tmp_path / "f.png"], r"not an evaluate-gait JSON object"),
      ([_write(tmp_path / "nogrid.json", "{}"), "--out", tmp_path / "f.png"], r"field 'grid' must be a non-empty"),
      ([_write(tmp_path / "list.json", "[1]"), "--out", tmp_path / "f.png"], r"not an evaluate-gait JSON object"),
      ([good, "--out", tmp_path], r"--out .* is a directory"),
      ([good, "--out", tmp_path / "f.txt"], r"ending in .png or .pdf"),
      ([good, "--out", good], r"ending in .png|is also an input"),
      ([good, good, "--labels", "one", "--out", tmp_path / "f.png"], r"expected one label per JSON \(2\), got 1"),
  ]
  for args, message in cases:
    expect_error(["compare-gait", *args], capsys, ARGS if "labels" in args else OUTPUTS, message,
                 absent=tmp_path / "f.png")


# ------------------------------------------------------------------------------ demo and motions


def test_demo_and_motions_refuse_bad_outputs(stage1_run, tmp_path, capsys):
  (tmp_path / "file").write_text("x")
  occupied = tmp_path / "occupied"
  shutil.copytree(stage1_run, occupied / "stage1")
  cases = [
      (["demo", "--out", tmp_path / "file"], OUTPUTS, r"--out .*file is a file; expected a folder"),
      (["demo", "--out", occupied], RUNS, r"holds files that are not an earlier demo's"),
      (["demo", "--minutes", "0"], ARGS, r"StoryConfig.minutes must be > 0"),
      (["demo", "--stand", "--num-envs", "0"], ARGS, r"num_envs \(--num-envs\) must be an int in \[1, 4096\]"),
      (["demo", "--stand", "--seconds", "-1"], ARGS, r"seconds \(--seconds\) must be in \(0, 60\]"),
      (["motions", "info", "builtin", "--plot", tmp_path], OUTPUTS, r"--plot .* is a directory"),
      (["motions", "info", "builtin", "--plot", tmp_path / "p.txt"], OUTPUTS, r"ending in .png"),
      (["motions", "plot", "builtin", "--clip", "stand", "--out", tmp_path], OUTPUTS, r"--out .* is a directory"),
      (["motions", "plot", tmp_path / "none.npz", "--clip", "x", "--out", tmp_path / "f.png"], ARGS,
       r"motion clips file not found"),
  ]
  for argv, category, message in cases:
    expect_error(argv, capsys, category, message, unchanged=occupied)


def test_a_batch_two_cpu_devices_cannot_split_writes_nothing(tmp_path):
  """`vqloco --cpu-devices 2 train-imitation` with 3 envs (a fresh process: the device count is fixed at JAX's
  start) fails before the run folder exists, so the corrected rerun is not refused as "already holds a run"."""
  import os
  import subprocess
  import sys
  from pathlib import Path

  from tests.reliability.conftest import tally

  repo = Path(__file__).resolve().parents[2]
  run = tmp_path / "run"
  env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(repo), os.environ.get("PYTHONPATH")]))}
  argv = [sys.executable, "-m", "vqloco.cli", "--cpu-devices", "2", "train-imitation", "--out", str(run),
          "--iterations", "1", "--set", "num_envs=3", "--set", "unroll_length=4", "--set", "num_minibatches=1"]
  done = subprocess.run(argv, cwd=repo, env=env, capture_output=True, text=True, timeout=120)  # imports: ~15 s
  lines = [ln for ln in done.stderr.splitlines() if ln.strip()]
  assert done.returncode == 2 and len(lines) == 1, done.stderr
  assert lines[0].startswith("vqloco train-imitation: error: config ppo.num_envs: expected a multiple of the number "
                             "of devices (2), got 3"), lines[0]
  assert not run.exists()
  tally(ARGS, "clear error")


def test_pretrained_names_are_checked_before_working(tmp_path, capsys):
  """``pretrained:NAME`` wherever a run is read: an unknown name, a missing stage or a bad output is one line."""
  cases = [
      (["evaluate-imitation", "pretrained:nope", "--json", tmp_path / "e.json"], RUNS,
       r"pretrained:nope: no such pretrained skill set; shipped: \['max'\]"),
      (["evaluate-imitation", "pretrained:max", "--json", tmp_path], OUTPUTS, r"evaluation JSON .* is a directory"),
      (["render", "pretrained:max", "--clip", "moonwalk", "--out", tmp_path / "v.mp4"], ARGS,
       r"has no clip 'moonwalk'; its clips are \["),
      (["record-demos", "pretrained:max", "--out", tmp_path], OUTPUTS, r"demos file .* is a directory"),
      (["stick", "pretrained:nope", "--path", "square", "--out", tmp_path / "o"], RUNS,
       r"pretrained:nope: no such pretrained skill set"),
      (["train-gait", "--stage1", "pretrained:nope", "--demos", tmp_path / "d.npz", "--out", tmp_path / "g"], RUNS,
       r"pretrained:nope: no such pretrained skill set"),
  ]
  for argv, category, message in cases:
    expect_error(argv, capsys, category, message, absent=tmp_path / "e.json")
