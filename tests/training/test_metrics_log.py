"""Metrics logging: wide CSV with late keys, resume truncation, TensorBoard events, throughput, progress bar."""

from __future__ import annotations

import io
import math
import struct

import numpy as np
import pytest

from vqloco.training import metrics_log as log_lib


def read_events(run_dir) -> list:
  """Every Event in ``run_dir/tb`` (TFRecord framing: u64 length, u32 crc, payload, u32 crc)."""
  from tensorboardX.proto import event_pb2

  events = []
  for path in sorted((run_dir / log_lib.TB_DIR).glob("events.out.tfevents.*")):
    data = path.read_bytes()
    offset = 0
    while offset < len(data):
      (length,) = struct.unpack("<Q", data[offset:offset + 8])
      events.append(event_pb2.Event.FromString(data[offset + 12:offset + 12 + length]))
      offset += 12 + length + 4
  return events


def scalars(events) -> dict[str, list[tuple[int, float]]]:
  out = {}
  for e in events:
    for v in e.summary.value:
      out.setdefault(v.tag, []).append((e.step, v.simple_value))
  return out


def test_csv_round_trip_with_a_late_key(tmp_path):
  with log_lib.MetricsLogger(tmp_path, tensorboard=False) as logger:
    logger.log(0, {"train/loss": 1.0})
    logger.log(1, {"train/loss": np.float32(0.5), "eval/return": 0.25})  # eval/return appears late
    logger.log(2, {"train/loss": math.nan, "vq/perplexity": 1e-5})
    logger.log(2, {"eval/return": 3})  # a second call at the same step (e.g. the evaluation)
    assert logger.keys == ("train/loss", "eval/return", "vq/perplexity")
  assert (tmp_path / "metrics.csv").read_text() == (
      "step,train/loss,eval/return,vq/perplexity\n"
      "0,1.0,,\n"
      "1,0.5,0.25,\n"
      "2,nan,,1e-05\n"
      "2,,3.0,\n"
  )
  data = log_lib.read_metrics(tmp_path)
  np.testing.assert_array_equal(data["step"], [0, 1, 2])
  np.testing.assert_array_equal(data["train/loss"], [1.0, 0.5, np.nan])
  np.testing.assert_array_equal(data["eval/return"], [np.nan, 0.25, 3.0])  # the two step-2 rows merged
  np.testing.assert_array_equal(data["vq/perplexity"], [np.nan, np.nan, 1e-5])
  # plain numpy reads it too (empty cells -> nan)
  table = np.genfromtxt(tmp_path / "metrics.csv", delimiter=",", names=True)
  np.testing.assert_array_equal(table["step"], [0, 1, 2, 2])
  np.testing.assert_array_equal(table["evalreturn"], [np.nan, 0.25, np.nan, 3.0])


def log_run(logger, steps) -> None:
  for step in steps:
    metrics = {"train/loss": 1.0 / (step + 1), "train/env_steps_per_s": 100.0 * step}
    if step >= 4:
      metrics["eval/return"] = step * 0.1  # first seen after the checkpoint at step 2
    logger.log(step, metrics)


def test_resume_truncates_to_the_checkpoint_and_matches_an_uninterrupted_run(tmp_path):
  with log_lib.MetricsLogger(tmp_path / "straight", tensorboard=False) as logger:
    log_run(logger, range(7))
  with log_lib.MetricsLogger(tmp_path / "killed", tensorboard=False) as logger:
    log_run(logger, range(6))  # killed after step 5; its last checkpoint is at step 2
  with open(tmp_path / "killed" / "metrics.csv", "a") as f:
    f.write("6,0.1")  # a torn line from the kill
  with log_lib.MetricsLogger(tmp_path / "killed", tensorboard=False, resume_from_step=2) as logger:
    assert logger.keys == ("train/loss", "train/env_steps_per_s")  # eval/return only came later
    assert (tmp_path / "killed" / "metrics.csv").read_text().splitlines()[-1].startswith("2,")
    log_run(logger, range(3, 7))
  straight = (tmp_path / "straight" / "metrics.csv").read_text()
  assert (tmp_path / "killed" / "metrics.csv").read_text() == straight
  assert straight.splitlines()[0] == "step,train/loss,train/env_steps_per_s,eval/return"
  assert len(straight.splitlines()) == 8


def test_existing_csv_needs_resume_or_overwrite(tmp_path):
  with log_lib.MetricsLogger(tmp_path, tensorboard=False) as logger:
    logger.log(0, {"train/a": 1.0})
  with pytest.raises(FileExistsError, match=r"metrics.csv exists: pass resume_from_step"):
    log_lib.MetricsLogger(tmp_path, tensorboard=False)
  with log_lib.MetricsLogger(tmp_path, tensorboard=False, overwrite=True) as logger:
    logger.log(0, {"train/b": 2.0})
  assert (tmp_path / "metrics.csv").read_text() == "step,train/b\n0,2.0\n"


def test_bad_input_raises_clear_errors(tmp_path):
  with log_lib.MetricsLogger(tmp_path, tensorboard=False) as logger:
    with pytest.raises(ValueError, match=r"metric key 'loss': expected 'namespace/name'"):
      logger.log(0, {"loss": 1.0})
    with pytest.raises(ValueError, match=r"metric 'train/x': expected one number, got ndarray \(2,\)"):
      logger.log(0, {"train/x": np.zeros(2)})
    with pytest.raises(ValueError, match=r"step must be an int >= 0, got -1"):
      logger.log(-1, {"train/x": 1.0})
    logger.log(5, {"train/x": 1.0})
    with pytest.raises(ValueError, match=r"step 4 is below the last logged step 5"):
      logger.log(4, {"train/x": 1.0})
  with pytest.raises(FileNotFoundError, match=r"metrics CSV not found: .*nothing/metrics.csv"):
    log_lib.read_metrics(tmp_path / "nothing")
  bad = tmp_path / "bad.csv"
  bad.write_text("step,train/x\n0,1.0\n1,2.0,3.0\n")
  with pytest.raises(ValueError, match=r"bad.csv line 3: 3 cells, expected 2"):
    log_lib.read_metrics(bad)
  bad.write_text("iteration,train/x\n")
  with pytest.raises(ValueError, match=r"header must start with 'step'"):
    log_lib.read_metrics(bad)


def test_tensorboard_events_hold_the_scalars_and_the_resume_purge(tmp_path):
  with log_lib.MetricsLogger(tmp_path) as logger:
    log_run(logger, range(5))
  tags = scalars(read_events(tmp_path))
  assert [s for s, _ in tags["train/loss"]] == [0, 1, 2, 3, 4]
  assert tags["train/loss"][1][1] == pytest.approx(0.5)
  assert tags["eval/return"] == [(4, pytest.approx(0.4))]
  with log_lib.MetricsLogger(tmp_path, resume_from_step=2) as logger:
    log_run(logger, range(3, 5))
  events = read_events(tmp_path)
  assert len(list((tmp_path / "tb").glob("events.out.tfevents.*"))) == 2
  # TensorBoard hides older events at steps >= 3 once it sees this session start.
  assert any(e.step == 3 and e.HasField("session_log") for e in events)
  assert len(scalars(events)["train/loss"]) == 5 + 2


def test_throughput_meter_with_a_fake_clock():
  now, cpu = [10.0], [(0.0, 100.0)]
  meter = log_lib.ThroughputMeter(env_steps=1000, walltime_s=50.0, clock=lambda: now[0], cpu_times=lambda: cpu[0])
  now[0], cpu[0] = 12.0, (50.0, 300.0)
  meter.mark(1500)  # e.g. the first (compiling) iteration: counted in walltime, left out of the rate
  now[0], cpu[0] = 16.0, (80.0, 700.0)
  m = meter.metrics(3500)
  # (3500 - 1500) steps / (16 - 12) s = 500 steps/s; walltime 50 + 2 + 4 = 56 s; steal (80 - 50) / (700 - 300)
  assert m == {"train/env_steps_per_s": 500.0, "train/walltime_s": 56.0, "train/env_steps": 3500.0,
               "host/cpu_steal_fraction": 0.075}
  cpu[0] = None  # no /proc/stat
  assert math.isnan(meter.metrics(3600)["host/cpu_steal_fraction"])


def test_cpu_steal_is_read_from_proc_stat(tmp_path):
  stat = tmp_path / "stat"
  stat.write_text("cpu  100 5 20 800 10 0 3 62 0 0\ncpu0 50 2 10 400 5 0 1 31 0 0\n")
  assert log_lib.read_cpu_steal(str(stat)) == (62.0, 1000.0)
  stat.write_text("intr 1 2 3\n")
  assert log_lib.read_cpu_steal(str(stat)) is None
  assert log_lib.read_cpu_steal(str(tmp_path / "missing")) is None


def test_progress_bar_disabled_and_enabled():
  with log_lib.ProgressBar(10, disable=True) as bar:
    for step in range(1, 11):
      bar.update(step, {"train/episode_return": 1.0})
  assert bar.disabled and bar.step == 10
  assert log_lib.ProgressBar(10, file=io.StringIO()).disabled  # not a terminal -> off
  out = io.StringIO()
  with log_lib.ProgressBar(10, initial=2, disable=False, file=out, mininterval=0.0) as bar:
    bar.update(5, {"train/episode_return": 12.3456, "vq/perplexity": 7, "train/kl": 0.1})
  text = out.getvalue()
  assert "5/10" in text and "episode_return=12.35" in text and "perplexity=7" in text
  assert "kl=" not in text  # only the selected keys are shown


def test_steal_summary_skips_unmeasured_rows():
  rows = {"step": np.arange(4), "host/cpu_steal_fraction": np.array([np.nan, 0.0, 0.3, 0.1])}
  assert log_lib.steal_summary(rows) == {"median": 0.1, "max": 0.3}
  assert log_lib.steal_summary({"step": np.arange(2)}) == {"median": None, "max": None}  # an older run


def test_host_loop_budget_and_stop_request(tmp_path):
  """The one host loop of both stages: the iteration budget, a stop request at an iteration boundary, the
  summary and the saved final state."""
  import numpy as np  # noqa: PLC0415
  from vqloco.training import checkpoint, host_loop  # noqa: PLC0415

  assert host_loop.budget(7, None, None) == (7, None) and host_loop.budget(7, 3, None) == (3, None)
  assert host_loop.budget(7, None, 0.5) == (None, 30.0)
  with pytest.raises(ValueError, match="iterations must be an int >= 1"):
    host_loop.budget(7, 0, None)

  class Stop:
    def __init__(self):
      self.requested = False

    def __bool__(self):
      return self.requested

  stop, calls = Stop(), []

  def step(state):
    calls.append(int(state["iteration"]))
    if len(calls) == 3:
      stop.requested = True  # e.g. SIGINT during the third iteration: it completes, then the loop ends
    return {"iteration": state["iteration"] + 1, "w": state["w"] * 2.0}, {"train/loss": float(len(calls))}

  cfg = host_loop.LoopConfig(run_dir=tmp_path, run_config={"format": 2}, steps_per_iteration=5,
                             checkpoint_every=2, progress=False)
  state = {"iteration": np.int32(0), "w": np.ones(2, np.float32)}
  summary = host_loop.run_training(cfg, step, state, 0, None, iterations=10, seconds=None, stop=stop)
  assert calls == [0, 1, 2] and summary["iterations"] == 3 and summary["env_steps"] == 15
  assert checkpoint.all_steps(tmp_path) == [2, 3] and "eval" not in summary
  saved, _ = checkpoint.load_checkpoint(tmp_path)
  np.testing.assert_array_equal(saved["w"], [8.0, 8.0])


def test_eval_records_round_trip_resume_and_bad_lines(tmp_path):
  """evals.jsonl: one line per evaluation; a resume keeps the lines up to its
  checkpoint; a fresh log replaces the file; malformed lines and steps going back are named errors."""
  log = log_lib.EvalRecordLog(tmp_path)
  log.append(10, {"clips": {"walk": {"normalized_return": 0.5}}, "n": [0, 1]})
  log.append(20, {"clips": {"walk": {"normalized_return": 0.75}}})
  log.append(30, {"clips": {"walk": {"normalized_return": float("nan")}}})
  records = log_lib.read_eval_records(tmp_path)
  assert [r["step"] for r in records] == [10, 20, 30]
  assert records[0]["record"] == {"clips": {"walk": {"normalized_return": 0.5}}, "n": [0, 1]}
  assert math.isnan(records[2]["record"]["clips"]["walk"]["normalized_return"])
  with pytest.raises(ValueError, match="below the last evaluation record's 30"):
    log.append(25, {})
  with pytest.raises(ValueError, match="not JSON-serialisable"):
    log.append(40, {"x": np.arange(2)})
  assert [r["step"] for r in log_lib.read_eval_records(tmp_path)] == [10, 20, 30]  # nothing half-written
  log_lib.EvalRecordLog(tmp_path, resume_from_step=20).append(25, {"k": 1})
  assert [r["step"] for r in log_lib.read_eval_records(tmp_path)] == [10, 20, 25]
  log_lib.EvalRecordLog(tmp_path)
  assert log_lib.read_eval_records(tmp_path) == [] and log_lib.read_eval_records(tmp_path / "none") == []
  path = tmp_path / log_lib.EVALS_JSONL
  path.write_text('{"step": 1, "record": {}}\n{"step": 1, "record": \n')
  with pytest.raises(ValueError, match=r"evals.jsonl, line 2: not JSON"):
    log_lib.read_eval_records(tmp_path)
  path.write_text('{"step": 1, "record": []}\n')
  with pytest.raises(ValueError, match="line 1: expected an object with an int step"):
    log_lib.read_eval_records(path)
  path.write_text('{"step": 5, "record": {}}\n{"step": 4, "record": {}}\n')
  with pytest.raises(ValueError, match="line 2: step 4 is below the previous line's 5"):
    log_lib.EvalRecordLog(tmp_path, resume_from_step=9)


def test_host_loop_appends_each_evaluation_record_and_resume_matches(tmp_path):
  """The host loop writes every evaluation's record (numpy values converted) to evals.jsonl at its
  iteration; a run stopped at 4 and resumed to 6 has the same file as one run to 6."""
  from vqloco.training import host_loop  # noqa: PLC0415

  def step(state):
    return {"iteration": state["iteration"] + 1, "w": state["w"] + 1.0}, {"train/loss": 1.0}

  def evaluate(state):
    w = float(state["w"][0])
    return host_loop.Evaluation({"eval/w": w}, {"clips": {"walk": {"normalized_return": np.float32(w / 10)}}})

  def run(run_dir, start, iterations, state):
    cfg = host_loop.LoopConfig(run_dir=run_dir, run_config={"format": 2}, steps_per_iteration=1,
                               checkpoint_every=2, eval_every=2, progress=False)
    return host_loop.run_training(cfg, step, state, start, None, iterations=iterations, seconds=None,
                                  evaluate=evaluate, resumed=bool(start))

  zero = {"iteration": np.int32(0), "w": np.zeros(1, np.float32)}
  run(tmp_path / "a", 0, 6, zero)
  run(tmp_path / "b", 0, 5, zero)  # its last line (step 4) and a later one the resume must drop
  log_lib.EvalRecordLog(tmp_path / "b", resume_from_step=5).append(5, {"late": True})
  run(tmp_path / "b", 4, 6, {"iteration": np.int32(4), "w": np.full(1, 4.0, np.float32)})
  a, b = log_lib.read_eval_records(tmp_path / "a"), log_lib.read_eval_records(tmp_path / "b")
  assert [r["step"] for r in a] == [2, 4, 6] and a == b
  assert a[-1]["record"]["clips"]["walk"]["normalized_return"] == pytest.approx(0.6)
