"""The one config engine: ``key=value`` parsing, type coercion, and copies of frozen config dataclasses with
dotted or bare keys replaced, every error naming the key and what was expected.

Two kinds of config use it:

* *sectioned* configs (:class:`SectionedConfig`: the training configs): scalar fields and one level of section
  dataclasses; a key is a dotted path (``ppo.num_envs``) or, when unambiguous, a bare field name
  (``num_envs``);
* *nested* configs (the env configs): dataclasses of any depth; keys are dotted paths only
  (``randomization.friction_power``), :func:`replace_fields`.

Both coerce values with :func:`coerce_value` and report bad input as ``config KEY: expected ..., got ...``.
Configs are never mutated: every function returns a new object.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import json
import types
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping

from vqloco.configs import resolve_config


def require(ok: bool, key: str, expected: str, got: Any) -> None:
  """Raises ``ValueError("config KEY: expected EXPECTED, got GOT")`` unless ``ok``."""
  if not ok:
    raise ValueError(f"config {key}: expected {expected}, got {got!r}")


# -------------------------------------------------------------------------------------------- parsing


def parse_text(text: str) -> Any:
  """JSON when it parses (numbers, true/false, null, lists), else the raw string."""
  try:
    return json.loads(text)
  except json.JSONDecodeError:
    lowered = text.lower()
    if lowered in ("true", "false"):
      return lowered == "true"
    if lowered in ("none", "null"):
      return None
    return text


def parse_overrides(overrides: Iterable[str]) -> dict[str, Any]:
  """``["a.b=1", ...]`` -> ``{"a.b": 1}`` (values by :func:`parse_text`).

  Raises:
    ValueError: an item without ``=``.
  """
  values = {}
  for item in overrides:
    if "=" not in item:
      raise ValueError(f"override {item!r}: expected the form key=value")
    key, text = item.split("=", 1)
    values[key.strip()] = parse_text(text.strip())
  return values


def split_overrides(overrides: Iterable[str], prefix: str) -> tuple[list[str], list[str]]:
  """(the ``prefix.key=value`` items with the prefix removed, the others), in order."""
  inside, outside = [], []
  for item in overrides:
    stripped = item.strip()
    if stripped.startswith(prefix + "."):
      inside.append(stripped[len(prefix) + 1:])
    else:
      outside.append(item)
  return inside, outside


def read_config_file(config_file: str | Path) -> dict[str, Any]:
  """The mapping of config sections in a JSON or TOML (``.toml``) file, or in a bundled config named
  ``config_file`` (vqloco.configs, e.g. ``stage1_cpu``).

  Raises:
    FileNotFoundError: no such file.
    ValueError: not valid JSON / TOML, or not an object at the top level.
  """
  path = resolve_config(config_file)
  kind = "TOML" if path.suffix == ".toml" else "JSON"
  try:
    if kind == "TOML":
      import tomllib  # noqa: PLC0415

      values = tomllib.loads(path.read_text())
    else:
      values = json.loads(path.read_text())
  except ValueError as e:  # json.JSONDecodeError, tomllib.TOMLDecodeError and UnicodeDecodeError are ValueErrors
    raise ValueError(f"config file {path}: not valid {kind}: {e}") from e
  if not isinstance(values, dict):
    raise ValueError(f"config file {path}: expected an object of config sections, got {type(values).__name__}")
  return values


# ------------------------------------------------------------------------------------------- coercion


def coerce_value(value: Any, hint: Any, key: str) -> Any:
  """Checks / converts a parsed (JSON or ``key=value``) value to the field type ``hint``: bool, int, float,
  str, enums, tuples (``"256,256"`` and a bare int are accepted for ``tuple[int, ...]``) and unions.

  Raises:
    ValueError: naming ``key`` and what was expected.
  """
  origin, args = typing.get_origin(hint), typing.get_args(hint)
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in args:
      return None
    if isinstance(value, str) and str in args:
      return value  # e.g. ActionSpace | str: the dataclass converts it
    return coerce_value(value, next(a for a in args if a is not type(None)), key)
  if origin is tuple:
    return _coerce_tuple(value, args, key)
  if isinstance(hint, type) and issubclass(hint, enum.Enum):
    try:
      return hint(value)
    except ValueError:
      raise ValueError(f"config {key}: expected one of {[m.value for m in hint]}, got {value!r}") from None
  if hint is bool:
    if isinstance(value, bool):
      return value
    raise ValueError(f"config {key}: expected true or false, got {value!r}")
  if hint is int:
    if isinstance(value, int) and not isinstance(value, bool):
      return value
    if isinstance(value, float) and value.is_integer():
      return int(value)
    raise ValueError(f"config {key}: expected an integer, got {value!r}")
  if hint is float:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
      return float(value)
    raise ValueError(f"config {key}: expected a number, got {value!r}")
  if hint is str:
    if isinstance(value, str):
      return value
    raise ValueError(f"config {key}: expected a string, got {value!r}")
  raise ValueError(f"config {key}: unsupported field type {hint}")  # pragma: no cover


def _coerce_tuple(value: Any, args: tuple, key: str) -> tuple:
  if isinstance(value, str):
    value = [parse_text(v.strip()) for v in value.replace("(", "").replace(")", "").split(",") if v.strip()]
  if isinstance(value, int) and not isinstance(value, bool):
    value = [value]
  if not isinstance(value, (list, tuple)):
    raise ValueError(f"config {key}: expected a list, got {value!r}")
  inner = args[:1] * len(value) if (len(args) == 2 and args[1] is Ellipsis) else args
  if len(inner) != len(value):
    raise ValueError(f"config {key}: expected a list of {len(inner)} values, got {value!r}")
  return tuple(coerce_value(v, t, key) for v, t in zip(value, inner))


# ------------------------------------------------------------------------------------- nested configs


def nest_keys(values: Mapping[str, Any], where: str) -> dict[str, Any]:
  """Dotted keys (``{"a.b": 1}``) and nested mappings (``{"a": {"b": 1}}``) -> one nested dict.

  Raises:
    ValueError: ``values`` is not a mapping, or a key is given both as a value and as a section.
  """
  if not isinstance(values, Mapping):
    raise ValueError(f"config {where}: expected a mapping, got {type(values).__name__}")
  out: dict[str, Any] = {}
  for key, value in values.items():
    head, _, rest = str(key).partition(".")
    if rest:
      out.setdefault(head, {})
      if not isinstance(out[head], dict):
        raise ValueError(f"config {where}.{head}: given both as a value and as a section")
      out[head][rest] = value
    elif isinstance(value, Mapping):
      out.setdefault(head, {}).update(value)
    else:
      out[head] = value
  return {k: nest_keys(v, f"{where}.{k}") if isinstance(v, dict) else v for k, v in out.items()}


def replace_fields(base: Any, values: Mapping[str, Any], where: str) -> Any:
  """A copy of the (nested) config dataclass ``base`` with ``values`` (dotted or nested keys) replaced.

  Raises:
    ValueError: an unknown key or a bad value, naming the dotted key ``where.key``.
  """
  values = nest_keys(values, where)
  hints = typing.get_type_hints(type(base))
  names = [f.name for f in dataclasses.fields(base)]
  changes = {}
  for key, value in values.items():
    if key not in names:
      raise ValueError(f"unknown config key {where}.{key}; valid keys: {names}")
    current = getattr(base, key)
    if dataclasses.is_dataclass(current):
      if not isinstance(value, Mapping):
        raise ValueError(f"config {where}.{key}: expected a mapping of {type(current).__name__} fields")
      changes[key] = replace_fields(current, value, f"{where}.{key}")
    else:
      changes[key] = coerce_value(value, hints[key], f"{where}.{key}")
  try:
    return dataclasses.replace(base, **changes)
  except (TypeError, ValueError) as e:
    if str(e).startswith("config "):  # already names its key
      raise
    raise ValueError(f"config {where}: {e}") from e


def with_overrides(base: Any, overrides: Iterable[str], where: str) -> Any:
  """:func:`replace_fields` with ``["key=value", ...]`` (keys relative to ``base``; values by
  :func:`parse_text`)."""
  return replace_fields(base, parse_overrides(overrides), where)


# ----------------------------------------------------------------------------------- sectioned configs


def _sections(cls: type) -> dict[str, type]:
  return {name: hint for name, hint in typing.get_type_hints(cls).items() if dataclasses.is_dataclass(hint)}


def leaf_types(cls: type) -> dict[str, Any]:
  """Dotted path -> resolved type hint of every leaf field of the sectioned config class ``cls``."""
  out = {}
  for name, hint in typing.get_type_hints(cls).items():
    if dataclasses.is_dataclass(hint):
      out.update({f"{name}.{sub}": sub_hint for sub, sub_hint in typing.get_type_hints(hint).items()})
    else:
      out[name] = hint
  return out


def resolve_key(key: str, paths: Iterable[str], what: str = "config") -> str:
  """The dotted path of ``key`` (itself, or the one path ending in it).

  Raises:
    ValueError: ``unknown <what> key`` with close matches and the valid keys, or an ambiguous bare key.
  """
  paths = list(paths)
  if key in paths:
    return key
  matches = [p for p in paths if p.split(".")[-1] == key]
  if len(matches) == 1:
    return matches[0]
  if len(matches) > 1:
    raise ValueError(f"{what} key {key!r} is ambiguous: use one of {matches}")
  close = difflib.get_close_matches(key, paths + [p.split(".")[-1] for p in paths], n=3)
  hint = f"; did you mean {close}?" if close else ""
  raise ValueError(f"unknown {what} key {key!r}{hint} Valid keys: {sorted(paths)}")


def flatten_sections(cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
  """Nested ``{section: {field: value}}`` and dotted/bare keys -> one flat ``{key: value}`` dict."""
  if not isinstance(values, Mapping):
    raise ValueError(f"config root: expected a mapping, got {type(values).__name__}")
  sections, out = _sections(cls), {}
  for key, value in values.items():
    if key in sections and isinstance(value, Mapping):
      out.update({f"{key}.{sub}": v for sub, v in value.items()})
    else:
      out[key] = value
  return out


class SectionedConfig:
  """``from_dict`` / ``with_values`` / ``with_overrides`` / ``to_dict`` for a frozen config dataclass whose
  fields are scalars or section dataclasses (``ppo``, ``vq``, ...). Keys are dotted paths or, when
  unambiguous, bare field names; errors say ``unknown <CONFIG_NAME> key``. ``KEY_ALIASES`` maps keys that
  older configs used to their current dotted path (a renamed key keeps working)."""

  CONFIG_NAME = "config"
  KEY_ALIASES: Mapping[str, str] = {}

  @classmethod
  def from_dict(cls, values: Mapping[str, Any]):
    """Builds a config from nested sections and/or dotted or bare keys."""
    return cls().with_values(flatten_sections(cls, values))

  def with_values(self, values: Mapping[str, Any]):
    """A copy with the given (dotted or bare) keys replaced; values are coerced to the field types."""
    types_ = leaf_types(type(self))
    sections: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, value in values.items():
      path = resolve_key(self.KEY_ALIASES.get(key, key), types_, self.CONFIG_NAME)
      coerced = coerce_value(value, types_[path], path)
      if "." in path:
        section, name = path.split(".")
        sections.setdefault(section, {})[name] = coerced
      else:
        top[path] = coerced
    for section, changes in sections.items():
      top[section] = dataclasses.replace(getattr(self, section), **changes)
    return dataclasses.replace(self, **top)

  def with_overrides(self, overrides: Iterable[str]):
    """A copy with ``["key=value", ...]`` applied; values are parsed as JSON when possible."""
    return self.with_values(parse_overrides(overrides))

  def to_dict(self) -> dict[str, Any]:
    """Nested JSON-able dict (tuples become lists); ``from_dict(to_dict())`` round-trips."""
    return json.loads(json.dumps(dataclasses.asdict(self)))
