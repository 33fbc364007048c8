"""Atomic orbax checkpoints of any training-state pytree, with the run config as JSON, and resume.

Run directory layout (self-describing)::

    run_dir/
      config.json                      the run's config (write_run_config / read_run_config)
      checkpoints/
        000000000040/                  one step, committed atomically by orbax
          commit_success.txt           written just before the commit rename
          state/                       the pytree (orbax StandardCheckpointHandler: OCDBT + array metadata)
          config/config.json           the full config at save time (incl. network-factory kwargs)
          extra/extra.json             optional caller JSON (walltime, env steps, ...)
          layout/layout.json           shapes/dtypes of zero-size leaves (orbax cannot store those) and
                                       a CRC-32 of every stored leaf (restores are checked against it)
        000000000040.orbax-checkpoint-tmp-<ns>/   a write in progress or a crashed one: never listed

Writes go through ``orbax.checkpoint.CheckpointManager``: every item of a step is written into a temporary
folder that is renamed to ``{step:012d}`` only once complete, so a crash mid-write never leaves a folder
that :func:`latest_step` would pick. Listing is stricter still: a step counts only when its folder holds
``commit_success.txt``, ``state/`` and ``config/config.json`` (a folder without them, as a non-atomic
file system could leave behind, is skipped). JAX PRNG keys, typed (``jax.random.key``) or raw uint32,
round-trip. Reading never deletes or modifies anything; a restore whose leaves do not match their saved
CRC-32, or whose files orbax cannot read, raises :class:`CorruptCheckpointError`. A resume
(:func:`restore_newest_intact`) then falls back to the newest intact step and moves the damaged newer ones to
``run_dir/corrupt_checkpoints/``, saying so. Paths are local file-system paths.

Several processes (vqloco.distributed) save and restore together: orbax writes each process's shards of
the state and process 0 the JSON items, so the run folder must be on a file system every process sees. The
CRC-32 of a leaf split over processes is taken over the whole array (gathered for it), so a checkpoint reads
back the same on any process count.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import sys
import zlib
from pathlib import Path
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp

from vqloco import distributed
from vqloco.fileio import write_text_atomic

CHECKPOINTS_DIR = "checkpoints"
CORRUPT_DIR = "corrupt_checkpoints"  # damaged step folders are moved here by a resume, never deleted
RUN_CONFIG_FILE = "config.json"
STATE_ITEM, CONFIG_ITEM, EXTRA_ITEM, LAYOUT_ITEM = "state", "config", "extra", "layout"
CONFIG_FILE, EXTRA_FILE, LAYOUT_FILE = "config.json", "extra.json", "layout.json"
COMMIT_MARKER = "commit_success.txt"  # orbax writes it into the temporary folder just before the rename
STEP_DIGITS = 12
DEFAULT_KEEP = 3
_STEP_NAME = re.compile(rf"^\d{{{STEP_DIGITS}}}$")
_MAX_LISTED = 8  # differences named in one error message

PathLike = str | os.PathLike


class CorruptCheckpointError(ValueError):
  """A complete-looking checkpoint step whose files cannot be read or whose data fail their checksums."""


# --------------------------------------------------------------------------------------------- JSON config


def to_json_dict(config: Any, *, name: str = "config") -> dict[str, Any]:
  """Converts a config (a mapping or a dataclass, nested) to a dict that ``json`` writes and reads back.

  Tuples become lists, numpy scalars and arrays become Python numbers and lists, nested dataclasses
  become dicts. The caller's object is not modified.

  Args:
    config: a Mapping with string keys or a dataclass instance.
    name: what to call the value in error messages.

  Returns:
    A new JSON-serialisable dict.

  Raises:
    ValueError: a key is not a string or a value has no JSON form; the message names the dotted field.
  """
  if dataclasses.is_dataclass(config) and not isinstance(config, type):
    config = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
  if not isinstance(config, Mapping):
    raise ValueError(f"{name}: expected a dict or a dataclass instance, got {type(config).__name__}")
  return _jsonable(config, name)


def _jsonable(value: Any, where: str) -> Any:
  if value is None or isinstance(value, (bool, int, float, str)):
    return value
  if isinstance(value, np.generic):
    return value.item()
  if isinstance(value, np.ndarray):
    return value.tolist()
  if dataclasses.is_dataclass(value) and not isinstance(value, type):
    return to_json_dict(value, name=where)
  if isinstance(value, Mapping):
    out = {}
    for key, item in value.items():
      if not isinstance(key, str):
        raise ValueError(f"{where}: keys must be strings for JSON, got {key!r}")
      out[key] = _jsonable(item, f"{where}.{key}")
    return out
  if isinstance(value, (list, tuple)):
    return [_jsonable(item, f"{where}[{i}]") for i, item in enumerate(value)]
  raise ValueError(f"{where}: {type(value).__name__} value {value!r} has no JSON form")


def _write_json_atomic(path: Path, payload: dict[str, Any]) -> None:
  """Writes JSON to a temporary file beside ``path`` and renames it over ``path`` (atomic on POSIX)."""
  write_text_atomic(path, json.dumps(payload, indent=2, sort_keys=True) + "\n")


def _read_json(path: Path, what: str) -> dict[str, Any]:
  if not path.is_file():
    raise FileNotFoundError(f"{what} not found: {path}")
  try:
    payload = json.loads(path.read_text())
  except (json.JSONDecodeError, UnicodeDecodeError) as e:
    raise ValueError(f"{what} {path} is not valid JSON: {e}") from e
  if not isinstance(payload, dict):
    raise ValueError(f"{what} {path}: expected a JSON object, got {type(payload).__name__}")
  return payload


def write_run_config(run_dir: PathLike, config: Any) -> Path:
  """Writes ``run_dir/config.json`` atomically (creating ``run_dir``); returns its path.

  Args:
    run_dir: the run directory.
    config: a mapping or dataclass, see :func:`to_json_dict`.
  """
  payload = to_json_dict(config)
  run_dir = Path(run_dir)
  run_dir.mkdir(parents=True, exist_ok=True)
  path = run_dir / RUN_CONFIG_FILE
  _write_json_atomic(path, payload)
  return path


def read_run_config(run_dir: PathLike) -> dict[str, Any]:
  """Reads ``run_dir/config.json``.

  Raises:
    FileNotFoundError: the run directory or its config.json is missing.
    ValueError: config.json is not a JSON object.
  """
  run_dir = _existing_run_dir(run_dir)
  return _read_json(run_dir / RUN_CONFIG_FILE, "run config")


def config_differences(
    saved: Mapping[str, Any], expected: Mapping[str, Any], defaults: Mapping[str, Any] | None = None
) -> list[str]:
  """Dotted keys whose JSON values differ between two configs (missing on one side counts), sorted.

  ``defaults`` (same nesting, any subset of the keys) forgives a key the saved config lacks when the expected
  value equals its default: a run saved before that option existed ran with the default.
  """
  saved, expected = to_json_dict(saved, name="saved"), to_json_dict(expected, name="expected")
  defaults = to_json_dict(defaults, name="defaults") if defaults else {}
  out = []
  for key in sorted(set(saved) | set(expected)):
    a, b = saved.get(key, _MISSING), expected.get(key, _MISSING)
    if isinstance(a, dict) and isinstance(b, dict):
      sub_defaults = defaults.get(key) if isinstance(defaults.get(key), dict) else None
      out += [f"{key}.{sub}" for sub in config_differences(a, b, sub_defaults)]
    elif a is _MISSING and key in defaults and defaults[key] == b:
      continue
    elif a != b:  # after to_json_dict: tuples are lists; 4 == 4.0 counts as equal
      out.append(key)
  return out


_MISSING = object()


def prepare_run_dir(
    run_dir: Path, config: Mapping[str, Any], resume: bool,
    write_files: Callable[[Path], None] | None = None, defaults: Mapping[str, Any] | None = None,
    upgrade: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
) -> int | None:
  """Starts a run directory or checks it for a resume; returns the step to resume from (None: fresh start).

  A new run gets ``write_files(run_dir)`` (e.g. the clips) and then ``config.json``, which marks the folder
  as holding a run and so is written last. A resume needs the same config (keys the saved one lacks may hold
  their ``defaults``, :func:`config_differences`; ``upgrade`` first converts a saved config of an older
  format); a folder with a config but no complete checkpoint starts afresh.

  The callers check the folder's state first (vqloco.validate.run_dirs.check_training_run_dir: a fresh start
  needs a folder without a run's files, a resume of a folder with them needs its config); here a fresh
  start refuses a folder that already holds a config.

  Raises:
    FileExistsError: the folder holds a run and ``resume`` is False.
    ValueError: a resume whose config differs (naming the keys).
  """
  run_dir = Path(run_dir)
  has_config = (run_dir / RUN_CONFIG_FILE).is_file()
  if has_config and not resume:
    raise FileExistsError(f"{run_dir} already holds a run ({RUN_CONFIG_FILE}); resume it or use a fresh folder")
  if has_config:
    saved = read_run_config(run_dir)
    diff = config_differences(upgrade(saved) if upgrade else saved, config, defaults)
    if diff:
      raise ValueError(f"cannot resume {run_dir}: its config differs in {diff} (resume with the same config)")
    step = latest_step(run_dir)
    if step is not None:
      return step
  run_dir.mkdir(parents=True, exist_ok=True)
  if write_files is not None:
    write_files(run_dir)
  write_run_config(run_dir, config)
  return None


# --------------------------------------------------------------------------------------- listing steps


def checkpoints_dir(run_dir: PathLike) -> Path:
  """``run_dir/checkpoints``."""
  return Path(run_dir) / CHECKPOINTS_DIR


def step_dir(run_dir: PathLike, step: int) -> Path:
  """``run_dir/checkpoints/{step:012d}``."""
  return checkpoints_dir(run_dir) / f"{_check_step(step):0{STEP_DIGITS}d}"


def _check_step(step: Any) -> int:
  if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 0:
    raise ValueError(f"checkpoint step must be an int >= 0, got {step!r}")
  return int(step)


def _existing_run_dir(run_dir: PathLike) -> Path:
  run_dir = Path(run_dir)
  if not run_dir.is_dir():
    raise FileNotFoundError(f"run directory {run_dir} does not exist")
  return run_dir


def _incomplete_reason(folder: Path) -> str | None:
  """Why ``folder`` is not a complete checkpoint, or None when it is."""
  if not (folder / COMMIT_MARKER).is_file():
    return f"no {COMMIT_MARKER} (the write did not commit)"
  if not (folder / STATE_ITEM).is_dir():
    return f"no {STATE_ITEM}/ folder"
  if not (folder / CONFIG_ITEM / CONFIG_FILE).is_file():
    return f"no {CONFIG_ITEM}/{CONFIG_FILE}"
  return None


def _step_folders(run_dir: PathLike) -> dict[int, Path]:
  folder = checkpoints_dir(run_dir)
  if not folder.is_dir():
    return {}
  return {int(p.name): p for p in folder.iterdir() if p.is_dir() and _STEP_NAME.match(p.name)}


def all_steps(run_dir: PathLike) -> list[int]:
  """The complete checkpoint steps under ``run_dir``, ascending (temporary and partial folders skipped).

  Raises:
    FileNotFoundError: ``run_dir`` does not exist.
  """
  _existing_run_dir(run_dir)
  return sorted(s for s, p in _step_folders(run_dir).items() if _incomplete_reason(p) is None)


def latest_step(run_dir: PathLike) -> int | None:
  """The newest complete checkpoint step under ``run_dir``, or None when there is none.

  Raises:
    FileNotFoundError: ``run_dir`` does not exist.
  """
  steps = all_steps(run_dir)
  return steps[-1] if steps else None


def _resolve_step(run_dir: PathLike, step: int | None) -> Path:
  """The folder of ``step`` (default: the latest), checked complete."""
  run_dir = _existing_run_dir(run_dir)
  if step is None:
    step = latest_step(run_dir)
    if step is None:
      partial = sorted(_step_folders(run_dir))
      note = f" (incomplete step folders ignored: {partial})" if partial else ""
      raise FileNotFoundError(f"no complete checkpoint in {checkpoints_dir(run_dir)}{note}")
  folder = step_dir(run_dir, step)
  if not folder.is_dir():
    raise FileNotFoundError(
        f"no checkpoint for step {step} at {folder}; complete steps: {all_steps(run_dir)}"
    )
  reason = _incomplete_reason(folder)
  if reason is not None:
    raise ValueError(f"checkpoint {folder} is incomplete: {reason}")
  return folder


# -------------------------------------------------------------------------------------------- loading


def _path_str(path: tuple) -> str:
  parts = []
  for k in path:
    for attr in ("key", "name", "idx"):
      if hasattr(k, attr):
        parts.append(str(getattr(k, attr)))
        break
    else:
      parts.append(str(k))
  return ".".join(parts)


def _default_sharding() -> jax.sharding.Sharding:
  return jax.sharding.SingleDeviceSharding(jax.local_devices()[0])


def _target_spec(leaf: Any) -> tuple[tuple[int, ...], np.dtype | None]:
  """(shape, dtype) a target leaf occupies on disk; typed PRNG keys are stored as their uint32 key data."""
  if isinstance(leaf, (jax.Array, jax.ShapeDtypeStruct)):
    if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
      data = jax.eval_shape(jax.random.key_data, jax.ShapeDtypeStruct(leaf.shape, leaf.dtype))
      return tuple(data.shape), np.dtype(data.dtype)
    return tuple(leaf.shape), np.dtype(leaf.dtype)
  if isinstance(leaf, (np.ndarray, np.generic)):
    return tuple(leaf.shape), np.dtype(leaf.dtype)
  return (), None  # Python scalar: its on-disk dtype follows jax's x64 setting, so only the shape counts


def _abstract_leaf(leaf: Any, where: str) -> Any:
  """What orbax restores ``leaf`` from: an abstract array with a sharding, or a numpy / Python value."""
  if isinstance(leaf, jax.Array):
    return jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=leaf.sharding)
  if isinstance(leaf, jax.ShapeDtypeStruct):
    sharding = leaf.sharding if leaf.sharding is not None else _default_sharding()
    return jax.ShapeDtypeStruct(leaf.shape, leaf.dtype, sharding=sharding)
  if isinstance(leaf, (np.ndarray, np.generic, bool, int, float)):
    return leaf
  raise ValueError(f"target leaf {where!r}: unsupported type {type(leaf).__name__}")


def _encode_zero_size(state: Any) -> tuple[Any, dict[str, dict[str, Any]]]:
  """Swaps zero-size arrays (orbax refuses them; mjx.Data has some) for 0-d zeros, noting shape/dtype."""
  zero_size = {}

  def encode(path, leaf):
    if isinstance(leaf, (jax.Array, np.ndarray)) and leaf.size == 0:
      if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
        raise ValueError(f"state leaf {_path_str(path)!r}: zero-size PRNG key arrays are not supported")
      zero_size[_path_str(path)] = {"shape": list(leaf.shape), "dtype": np.dtype(leaf.dtype).name}
      return np.zeros((), leaf.dtype)
    return leaf

  return jax.tree_util.tree_map_with_path(encode, state), zero_size


def _decode_zero_size(restored: Any, zero_size: Mapping[str, Any], target: Any | None) -> Any:
  """Puts back the zero-size arrays :func:`_encode_zero_size` swapped out, as the target's leaf types."""
  if not zero_size:
    return restored
  wanted = {} if target is None else {_path_str(p): x for p, x in jax.tree_util.tree_flatten_with_path(target)[0]}

  def decode(path, leaf):
    entry = zero_size.get(_path_str(path))
    if entry is None:
      return leaf
    zeros = np.zeros(entry["shape"], jnp.dtype(entry["dtype"]))
    like = wanted.get(_path_str(path))
    if isinstance(like, np.ndarray):
      return zeros
    sharding = getattr(like, "sharding", None) or _default_sharding()
    if sharding.is_fully_addressable:
      return jax.device_put(zeros, sharding)
    return distributed.to_global(zeros, sharding)

  return jax.tree_util.tree_map_with_path(decode, restored)


def _saved_specs(saved_tree: Any, zero_size: Mapping[str, Any]) -> dict[str, tuple[tuple, np.dtype | None]]:
  """path -> (shape, on-disk dtype; None for Python scalars) of the saved leaves."""
  specs = {}
  for path, meta in jax.tree_util.tree_flatten_with_path(saved_tree)[0]:
    key = _path_str(path)
    if key in zero_size:
      specs[key] = (tuple(zero_size[key]["shape"]), jnp.dtype(zero_size[key]["dtype"]))
    else:
      scalar = isinstance(meta, ocp.metadata.ScalarMetadata)
      specs[key] = (tuple(meta.shape), None if scalar else np.dtype(meta.dtype))
  return specs


def _structure_mismatches(saved: Mapping[str, tuple], target: Any) -> list[str]:
  wanted = {_path_str(p): x for p, x in jax.tree_util.tree_flatten_with_path(target)[0]}
  out = [f"missing in the checkpoint: {k}" for k in sorted(set(wanted) - set(saved))]
  out += [f"saved but not in the target: {k}" for k in sorted(set(saved) - set(wanted))]
  for key in sorted(set(saved) & set(wanted)):
    (shape, dtype), (saved_shape, saved_dtype) = _target_spec(wanted[key]), saved[key]
    if saved_shape != shape:
      out.append(f"{key}: saved shape {saved_shape}, target {shape}")
    elif dtype is not None and saved_dtype is not None and saved_dtype != dtype:
      out.append(f"{key}: saved dtype {saved_dtype}, target {dtype}")
  return out


def _read_layout(folder: Path) -> dict[str, Any]:
  """The step's layout JSON (``zero_size``, ``crc32``); empty for steps saved without one."""
  path = folder / LAYOUT_ITEM / LAYOUT_FILE
  if not path.exists():
    return {}
  try:
    return _read_json(path, "checkpoint layout")
  except ValueError as err:
    raise CorruptCheckpointError(str(err)) from err


def _leaf_checksums(tree: Any) -> dict[str, str]:
  """CRC-32 (hex) of the dtype, shape and bytes of every array leaf, by dotted path (Python scalars skipped)."""
  out = {}
  for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
    if isinstance(leaf, jax.Array) and jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
      leaf = jax.random.key_data(leaf)
    if not isinstance(leaf, (jax.Array, np.ndarray, np.generic)):
      continue
    value = np.ascontiguousarray(distributed.host_value(leaf))  # a leaf split over processes is gathered
    header = f"{value.dtype.str}{value.shape}".encode()
    out[_path_str(path)] = f"{zlib.crc32(value.tobytes(), zlib.crc32(header)):08x}"
  return out


def _verify_checksums(state_dir: Path, restored: Any, saved: Mapping[str, str]) -> None:
  got = _leaf_checksums(restored)
  bad = sorted(k for k, crc in saved.items() if got.get(k, crc) != crc)
  if bad:
    more = f" (and {len(bad) - _MAX_LISTED} more)" if len(bad) > _MAX_LISTED else ""
    raise CorruptCheckpointError(f"checkpoint {state_dir} is corrupt: {len(bad)} array(s) differ from their saved "
                                 f"checksums: {', '.join(bad[:_MAX_LISTED])}{more}")


def _restore_abstract(saved_tree: Any, zero_size: Mapping[str, Any], target: Any | None) -> Any:
  """The abstract tree orbax restores into: the saved layout on the first device, or the target's."""
  device = _default_sharding()
  if target is None:
    return jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device), saved_tree)

  def leaf(path, x):
    key = _path_str(path)
    if key in zero_size:  # stored as a 0-d placeholder
      return jax.ShapeDtypeStruct((), jnp.dtype(zero_size[key]["dtype"]), sharding=device)
    return _abstract_leaf(x, key)

  return jax.tree_util.tree_map_with_path(leaf, target)


def _restore_state(folder: Path, target: Any | None) -> Any:
  state_dir = Path(os.path.abspath(folder / STATE_ITEM))  # orbax's tensorstore paths must be absolute
  layout = _read_layout(folder)
  zero_size = layout.get("zero_size", {})
  handler = ocp.StandardCheckpointHandler()  # the item's own handler: no step-level metadata needed
  try:
    try:
      saved_tree = handler.metadata(state_dir).tree
    except Exception as e:  # orbax raises assorted types for unreadable metadata
      raise CorruptCheckpointError(f"checkpoint {state_dir} is corrupt (cannot read its metadata): {e}") from e
    if target is not None:
      problems = _structure_mismatches(_saved_specs(saved_tree, zero_size), target)
      if problems:
        more = f" (and {len(problems) - _MAX_LISTED} more)" if len(problems) > _MAX_LISTED else ""
        raise ValueError(
            f"checkpoint {state_dir} does not match the target structure: "
            + "; ".join(problems[:_MAX_LISTED]) + more
        )
    abstract = _restore_abstract(saved_tree, zero_size, target)
    try:
      restored = handler.restore(state_dir, args=ocp.args.StandardRestore(abstract))
    except Exception as e:
      raise CorruptCheckpointError(
          f"checkpoint {state_dir} is corrupt or unreadable: {type(e).__name__}: {e}") from e
  finally:
    handler.close()
  if "crc32" in layout:
    _verify_checksums(state_dir, restored, layout["crc32"])
  restored = _decode_zero_size(restored, zero_size, target)
  if target is not None and jax.tree.structure(restored) != jax.tree.structure(target):
    raise ValueError(f"checkpoint {state_dir}: restored tree structure differs from the target's")
  return restored


def load_checkpoint(
    run_dir: PathLike,
    step: int | None = None,
    target: Any | None = None,
    *,
    expected_config: Mapping[str, Any] | None = None,
    config_defaults: Mapping[str, Any] | None = None,
    config_upgrade: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
) -> tuple[Any, dict[str, Any]]:
  """Restores a saved training state and the config saved with it.

  Args:
    run_dir: the run directory.
    step: the step to restore; None restores the latest complete one.
    target: optional pytree (concrete arrays or ``jax.ShapeDtypeStruct``) of the saved structure; the
      state comes back with exactly its tree structure, dtypes and shardings (abstract leaves without a
      sharding go to the first local device). Without it: nested dicts/lists of arrays on the first
      local device, typed PRNG keys included.
    expected_config: when given, the saved config must equal it (see :func:`config_differences`).
    config_defaults: defaults forgiven where the saved config lacks a key (:func:`config_differences`).
    config_upgrade: converts a saved config of an older format before it is compared.

  Returns:
    ``(state, config)``.

  Raises:
    FileNotFoundError: missing run directory, no complete checkpoint, or no checkpoint for ``step``.
    ValueError: an incomplete or corrupt checkpoint, a target of another structure / shape / dtype, or
      a config different from ``expected_config``; each message names the path and the problem.
  """
  folder = _resolve_step(run_dir, step)
  try:
    config = _read_json(folder / CONFIG_ITEM / CONFIG_FILE, "checkpoint config")
  except ValueError as err:
    raise CorruptCheckpointError(str(err)) from err
  if expected_config is not None:
    diff = config_differences(config_upgrade(config) if config_upgrade else config, expected_config,
                              config_defaults)
    if diff:
      raise ValueError(f"checkpoint {folder} was saved with a different config; differing keys: {diff}")
  return _restore_state(folder, target), config


def load_extra_json(run_dir: PathLike, step: int | None = None) -> dict[str, Any] | None:
  """The ``extra_json`` saved with a step (default: the latest), or None when none was saved."""
  folder = _resolve_step(run_dir, step)
  path = folder / EXTRA_ITEM / EXTRA_FILE
  try:
    return _read_json(path, "checkpoint extra JSON") if path.exists() else None
  except ValueError as err:
    raise CorruptCheckpointError(str(err)) from err


def _one_line(text: str, limit: int = 300) -> str:
  text = " ".join(str(text).split())
  return text if len(text) <= limit else text[: limit - 3] + "..."


def _move_aside(run_dir: Path, folder: Path) -> Path:
  """Moves a damaged step folder to ``run_dir/corrupt_checkpoints/`` (a numbered name if taken)."""
  dest_dir = Path(run_dir) / CORRUPT_DIR
  dest_dir.mkdir(exist_ok=True)
  dest, n = dest_dir / folder.name, 1
  while dest.exists():
    dest, n = dest_dir / f"{folder.name}.{n}", n + 1
  shutil.move(str(folder), str(dest))
  return dest


def _warn(line: str) -> None:
  print(f"vqloco: warning: {line}", file=sys.stderr, flush=True)


def restore_newest_intact(
    run_dir: PathLike,
    target: Any,
    *,
    expected_config: Mapping[str, Any] | None = None,
    config_defaults: Mapping[str, Any] | None = None,
    config_upgrade: Callable[[Mapping[str, Any]], Mapping[str, Any]] | None = None,
    report: Callable[[str], None] = _warn,
) -> tuple[Any, int, dict[str, Any] | None]:
  """For a resume: restores the newest step whose files read back intact, as :func:`load_checkpoint`.

  Newer step folders that are incomplete or corrupt (:class:`CorruptCheckpointError`) are moved to
  ``run_dir/corrupt_checkpoints/`` (never deleted) and each is reported as one line through ``report``
  (default: a warning on stderr), so the run continues from the intact step and later saves do not collide.

  Returns:
    ``(state, step, extra JSON or None)``.

  Raises:
    FileNotFoundError: no step folder at all.
    CorruptCheckpointError: no step is intact (nothing is moved then).
    ValueError: an intact step saved with another config, or of another structure than ``target``.
  """
  run_dir = _existing_run_dir(run_dir)
  folders = _step_folders(run_dir)
  if not folders:
    raise FileNotFoundError(f"no checkpoint in {checkpoints_dir(run_dir)}")
  damaged: list[tuple[int, str]] = []
  for step in sorted(folders, reverse=True):
    reason = _incomplete_reason(folders[step])
    if reason is None:
      try:
        state, _ = load_checkpoint(run_dir, step, target, expected_config=expected_config,
                                   config_defaults=config_defaults, config_upgrade=config_upgrade)
        extra = load_extra_json(run_dir, step)
        break
      except CorruptCheckpointError as err:
        reason = str(err)
    damaged.append((step, _one_line(reason)))
  else:
    listed = "; ".join(f"step {s}: {r}" for s, r in damaged[:_MAX_LISTED])
    raise CorruptCheckpointError(f"no intact checkpoint in {checkpoints_dir(run_dir)} to resume from ({listed})")
  for bad, reason in damaged:
    if not distributed.is_primary():  # several processes: process 0 moves the folder and reports
      continue
    dest = _move_aside(run_dir, folders[bad])
    report(f"checkpoint step {bad} of {run_dir} is damaged ({reason}); moved it to {dest} and resumed from the "
           f"newest intact step {step}")
  if damaged:
    distributed.barrier("vqloco_damaged_checkpoints_moved")
  return state, step, extra


# --------------------------------------------------------------------------------------------- saving


class Checkpointer:
  """Saves steps of one run directory; one orbax ``CheckpointManager`` kept open across saves.

  ``async_save=True`` returns from :meth:`save` once the arrays are copied off the device (they may then
  be donated or deleted) and writes in a background thread; call :meth:`wait_until_finished` or
  :meth:`close` before reading the step back. Only complete steps count toward ``keep``.
  """

  def __init__(self, run_dir: PathLike, *, keep: int | None = DEFAULT_KEEP, async_save: bool = False):
    """Opens (creating) ``run_dir/checkpoints``.

    Args:
      run_dir: the run directory.
      keep: how many of the newest complete steps to keep; None keeps all.
      async_save: write in the background.
    """
    if keep is not None and (isinstance(keep, bool) or not isinstance(keep, int) or keep < 1):
      raise ValueError(f"keep must be None or an int >= 1, got {keep!r}")
    self.run_dir = Path(os.path.abspath(run_dir))  # orbax's tensorstore paths must be absolute
    self.keep = keep
    self.async_save = async_save
    options = ocp.CheckpointManagerOptions(
        max_to_keep=None,  # pruned here so that only complete steps count
        step_format_fixed_length=STEP_DIGITS,
        enable_async_checkpointing=async_save,
        cleanup_tmp_directories=True,  # leftovers of crashed writes
        create=True,
    )
    self._manager = ocp.CheckpointManager(
        checkpoints_dir(self.run_dir),
        options=options,
        item_handlers={
            STATE_ITEM: ocp.StandardCheckpointHandler(),
            CONFIG_ITEM: ocp.JsonCheckpointHandler(CONFIG_FILE),
            EXTRA_ITEM: ocp.JsonCheckpointHandler(EXTRA_FILE),
            LAYOUT_ITEM: ocp.JsonCheckpointHandler(LAYOUT_FILE),
        },
    )

  def save(
      self, step: int, state: Any, *, config: Any, extra_json: Mapping[str, Any] | None = None
  ) -> Path:
    """Writes ``state`` (any pytree of arrays / scalars), ``config`` and ``extra_json`` as ``step``.

    Args:
      step: the step number (e.g. the iteration); must be newer than every complete saved step.
      state: the pytree (params, optimizer, normalizer, sampler scores, PRNG key, iteration, ...).
      config: the full config (mapping or dataclass), JSON-serialisable via :func:`to_json_dict`.
      extra_json: optional JSON-serialisable mapping stored beside it.

    Returns:
      The step folder (complete on return unless ``async_save``).

    Raises:
      ValueError: a bad step, a step not newer than the latest complete one, or non-JSON config/extra.
    """
    step = _check_step(step)
    state, zero_size = _encode_zero_size(state)
    items = {
        STATE_ITEM: ocp.args.StandardSave(state),
        CONFIG_ITEM: ocp.args.JsonSave(to_json_dict(config)),
        LAYOUT_ITEM: ocp.args.JsonSave({"zero_size": zero_size, "crc32": _leaf_checksums(state)}),
    }
    if extra_json is not None:
      items[EXTRA_ITEM] = ocp.args.JsonSave(to_json_dict(extra_json, name="extra_json"))
    self._manager.wait_until_finished()
    self._prune()
    newest = latest_step(self.run_dir)
    if newest is not None and step <= newest:
      raise ValueError(
          f"cannot save step {step} in {checkpoints_dir(self.run_dir)}: step {newest} is already saved "
          "(resume from the latest step, or use a fresh run directory)"
      )
    self._remove_partial(step)
    self._manager.save(step, args=ocp.args.Composite(**items), force=True)
    if not self.async_save:
      self._manager.wait_until_finished()
      self._prune()
    return step_dir(self.run_dir, step)

  def _remove_partial(self, step: int) -> None:
    """Deletes a final-named but incomplete folder of ``step`` (a crash on a non-atomic file system)."""
    folder = step_dir(self.run_dir, step)
    if folder.exists():
      if jax.process_index() == 0:
        shutil.rmtree(folder)
      if jax.process_count() > 1:
        from jax.experimental import multihost_utils  # noqa: PLC0415

        multihost_utils.sync_global_devices(f"vqloco_checkpoint_remove_partial_{step}")
      self._manager.reload()

  def _prune(self) -> None:
    if self.keep is None:
      return
    complete = all_steps(self.run_dir)
    if len(complete) <= self.keep:
      return
    self._manager.reload()
    for old in complete[: -self.keep]:
      self._manager.delete(old)

  def wait_until_finished(self) -> None:
    """Blocks until a background save has committed, then prunes to ``keep``."""
    self._manager.wait_until_finished()
    self._prune()

  def all_steps(self) -> list[int]:
    """Complete steps, ascending."""
    return all_steps(self.run_dir)

  def latest_step(self) -> int | None:
    """The newest complete step, or None."""
    return latest_step(self.run_dir)

  def close(self) -> None:
    """Waits for a background save, prunes, and releases orbax's threads."""
    self.wait_until_finished()
    self._manager.close()

  def __enter__(self) -> Checkpointer:
    return self

  def __exit__(self, *exc: Any) -> None:
    self.close()


def save_checkpoint(
    run_dir: PathLike,
    step: int,
    state: Any,
    *,
    config: Any,
    extra_json: Mapping[str, Any] | None = None,
    keep: int | None = DEFAULT_KEEP,
) -> Path:
  """Writes one step synchronously and atomically to ``run_dir/checkpoints/{step:012d}``, keeping ``keep``.

  See :meth:`Checkpointer.save` for the arguments; a host loop saving often should keep one
  :class:`Checkpointer` open instead (and may use ``async_save``).

  Returns:
    The committed step folder.
  """
  with Checkpointer(run_dir, keep=keep) as checkpointer:
    return checkpointer.save(step, state, config=config, extra_json=extra_json)
