"""Config dataclasses to and from JSON, and the differences between two configs."""

from __future__ import annotations

import dataclasses
import json
import os
import types
import typing
from typing import Any, Literal


def to_dict(cfg: Any) -> dict:
  """A nested dataclass as plain JSON-able dicts (tuples become lists)."""
  return json.loads(json.dumps(dataclasses.asdict(cfg)))


def from_dict(cls: type, data: dict, prefix: str = "") -> Any:
  """Rebuilds the frozen dataclass `cls` from `to_dict` output, checking every value's JSON
  type against its field's type (ranges and choices are the config's `validate`); fields that
  `data` lacks keep their defaults.

  Raises:
    ValueError: on a field `cls` does not have, one without a default that `data` lacks, or a
      value of the wrong type, naming the field (dotted, after `prefix`).
  """
  if not isinstance(data, dict):
    raise ValueError(f"{prefix.rstrip('.') or cls.__name__} must be an object of "
                     f"{cls.__name__} fields, got {data!r}")
  hints = typing.get_type_hints(cls)
  names = {f.name for f in dataclasses.fields(cls)}
  unknown = sorted(set(data) - names)
  if unknown:
    raise ValueError(f"unknown {cls.__name__} field(s) {', '.join(prefix + u for u in unknown)}")
  missing = [f.name for f in dataclasses.fields(cls) if f.name not in data
             and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
  if missing:
    raise ValueError(f"missing {cls.__name__} field(s) {', '.join(prefix + m for m in missing)}")
  kwargs = {name: _coerce(hints[name], value, prefix + name) for name, value in data.items()}
  return cls(**kwargs)


def _coerce(hint: Any, value: Any, name: str) -> Any:
  """`value` as the type `hint` of field `name` (lists become tuples, ints in float fields
  floats), or ValueError naming the field."""
  origin, args = typing.get_origin(hint), typing.get_args(hint)
  if dataclasses.is_dataclass(hint):
    return from_dict(hint, value, name + ".")
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in args:
      return None
    return _coerce(next(a for a in args if a is not type(None)), value, name)
  if origin is Literal:
    return _coerce(type(args[0]), value, name)
  if origin is tuple:
    return _coerce_tuple(args, value, name)
  if _is_a(hint, value):
    return float(value) if hint is float else value
  raise ValueError(f"{name} must be {_NAMES.get(hint, hint)}, got {value!r}")


_NAMES = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _is_a(hint: Any, value: Any) -> bool:
  """Whether a JSON value fits the scalar type `hint` (no bool for a number)."""
  if hint is float:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
  if hint is int:
    return isinstance(value, int) and not isinstance(value, bool)
  return isinstance(value, hint)


def _coerce_tuple(args: tuple, value: Any, name: str) -> tuple:
  if not isinstance(value, list):
    raise ValueError(f"{name} must be a list, got {value!r}")
  items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
  if len(items) != len(value):
    raise ValueError(f"{name} must hold {len(items)} values, got {value!r}")
  return tuple(_coerce(h, v, f"{name}[{i}]") for i, (h, v) in enumerate(zip(items, value)))


def write_atomic(path: str, text: str) -> None:
  """Writes `text` to `path` atomically: a temporary file beside it, renamed over it, so a
  reader (or a kill) never sees half of it."""
  tmp = f"{path}.tmp"
  with open(tmp, "w") as f:
    f.write(text)
  os.replace(tmp, path)


def save(cfg: Any, path: str) -> None:
  """Writes `cfg` as indented JSON to `path` (atomically, `write_atomic`)."""
  write_atomic(path, json.dumps(to_dict(cfg), indent=2, sort_keys=True) + "\n")


def load(cls: type, path: str) -> Any:
  """Reads a config written by `save`, typed and checked as `from_dict` does.

  Raises:
    ValueError: on text that is not JSON, or a field that `from_dict` refuses.
    OSError: when `path` cannot be read.
  """
  with open(path) as f:
    return from_dict(cls, json.load(f))


def load_valid(cls: type, path: str) -> Any:
  """`load`, then the config's own `validate()`.

  Raises:
    ValueError: 'cannot read <path>: <why>' when it cannot be read, is not JSON, or a field
      is refused by `from_dict` or `validate`.
  """
  try:
    cfg = load(cls, path)
    cfg.validate()
  except (OSError, ValueError, TypeError) as e:
    raise ValueError(f"cannot read {path}: {e}") from e
  return cfg


def field(cfg: Any, dotted: str) -> Any:
  """The value of a dotted field of a config, e.g. 'hl.entropy_cost' or 'env.arena.n_walls'
  (the names `differences` returns)."""
  for name in dotted.split("."):
    cfg = getattr(cfg, name)
  return cfg


def differences(a: Any, b: Any, ignore: tuple[str, ...] = ()) -> list[str]:
  """Dotted names of the fields whose values differ between two configs of one class,
  e.g. ['env.arena.n_walls', 'seed']; `ignore` names top-level fields to skip."""
  da, db = to_dict(a), to_dict(b)
  for name in ignore:
    da.pop(name, None)
    db.pop(name, None)
  return _diff(da, db, "")


def _diff(a: dict, b: dict, prefix: str) -> list[str]:
  out = []
  for key in sorted(set(a) | set(b)):
    va, vb = a.get(key), b.get(key)
    if isinstance(va, dict) and isinstance(vb, dict):
      out += _diff(va, vb, f"{prefix}{key}.")
    elif va != vb:
      out.append(f"{prefix}{key}")
  return out
