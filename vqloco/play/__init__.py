"""``vqloco play``: steer a trained robot live in a browser (vqloco.play.app), simulated in native MuJoCo by
its exported policy (vqloco.play.session)."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from vqloco.deploy import spec as spec_lib

DEFAULT_TARGET = "pretrained:max"
CACHE_DIR = Path.home() / ".cache" / "vqloco" / "play"


def resolve_export(target: str, stage: int, cache_dir: Path = CACHE_DIR) -> Path:
  """The export directory to play: ``target`` itself when it holds a policy.json, the shipped export of
  ``pretrained:NAME``'s stage-``stage`` policy (``vqloco/pretrained/NAME/export_stage<stage>``, so a fresh
  install plays without exporting), else the export of the run, made once and cached under ``cache_dir``.

  Raises:
    FileNotFoundError: no such run or export; ValueError: a run or export of the other stage.
  """
  path = Path(target)
  shipped = shipped_export(target, stage)
  if (path / spec_lib.SPEC_FILE).is_file():
    export_dir = path
  elif shipped is not None:
    export_dir = shipped
  else:
    run_dir = _run_dir(target, stage)
    config = json.loads((run_dir / "config.json").read_text())
    kind = 2 if config.get("kind") == "gait_activation" else 1
    if kind != stage:
      hint = " (pass --stage1 to play the tracker on its clips)" if stage == 2 else ""
      raise ValueError(f"{target} is a stage-{kind} run; play needs a stage-{stage} run here{hint}")
    steps = sorted(p.name for p in (run_dir / "checkpoints").glob("[0-9]*")) if (run_dir / "checkpoints").is_dir() \
        else []
    policy_file = run_dir / "policy.npz"
    stamp = steps[-1] if steps else (str(policy_file.stat().st_mtime_ns) if policy_file.is_file() else "")
    key = hashlib.sha1(f"{run_dir.resolve()}|{stamp}".encode() + json.dumps(config).encode()).hexdigest()[:16]
    export_dir = cache_dir / key
    if not (export_dir / spec_lib.SPEC_FILE).is_file():
      from vqloco.export import export as export_lib  # noqa: PLC0415  (JAX: only to export a run once)

      export_lib.export_policy(run_dir, export_dir)
  spec = spec_lib.read_spec(export_dir)
  if spec.stage != stage:
    hint = " (pass --stage1 to play the tracker on its clips)" if stage == 2 else ""
    raise ValueError(f"{target} holds a stage-{spec.stage} policy; play needs stage {stage} here{hint}")
  return export_dir


def shipped_export(target: str, stage: int) -> Path | None:
  """The shipped export folder of ``pretrained:NAME``'s stage-``stage`` policy, or None (another target, or
  a skill set shipped without one)."""
  from vqloco import paths  # noqa: PLC0415

  if not target.startswith(paths.PRETRAINED_PREFIX):
    return None
  folder = paths.pretrained_export_dir(target[len(paths.PRETRAINED_PREFIX):], stage)
  return folder if (folder / spec_lib.SPEC_FILE).is_file() else None


def _run_dir(target: str, stage: int) -> Path:
  """The run directory of a path or ``pretrained:NAME`` (its stage-``stage`` policy), without importing JAX."""
  from vqloco import paths  # noqa: PLC0415

  run_dir = paths.resolve_run_dir(target, stage=f"stage{stage}") if target.startswith("pretrained:") else Path(target)
  if not run_dir.is_dir():
    raise FileNotFoundError(f"run directory not found: {run_dir}")
  if not (run_dir / "config.json").is_file():
    raise FileNotFoundError(f"{run_dir} holds neither a run (config.json) nor an export (policy.json)")
  return run_dir


def run_play(target: str = DEFAULT_TARGET, *, port: int = 8080, host: str = "127.0.0.1", stage: int = 2,
             clip: str | None = None, seconds: float | None = None, record_dir: str | Path = "vqloco_play",
             friction: float = 1.0, log=print) -> dict:
  """Serves the play page until Ctrl+C (or ``seconds``); returns ``{"url", "steps", "control_hz",
  "cpu_ms_per_step"}``."""
  start = time.perf_counter()
  from vqloco.deploy import load_exported  # noqa: PLC0415
  from vqloco.play.app import PlayApp  # noqa: PLC0415
  from vqloco.play.session import PlaySession  # noqa: PLC0415

  exported = load_exported(resolve_export(target, stage), backend="numpy")
  if clip is not None and stage == 2:
    raise ValueError("--clip picks a clip of the stage-1 tracker; pass --stage1 with it")
  session = PlaySession(exported, clip=clip, friction=friction)
  app = PlayApp(session, host=host, port=port, record_dir=record_dir)
  log(f"vqloco play: {app.url} — stage-{exported.spec.stage} policy of "
      f"{exported.spec.sections['source']['run_dir']} (ready in {time.perf_counter() - start:.1f} s; Ctrl+C stops)")
  try:
    app.run(seconds)
  except KeyboardInterrupt:
    pass
  finally:
    app.stop()
  return {"url": app.url, "steps": app.steps_done, "control_hz": app.rate.hz, "cpu_ms_per_step": app.cpu_ms_per_step}
