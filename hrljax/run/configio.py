"""Config dataclasses to and from JSON, and the differences between two configs."""

from __future__ import annotations

import dataclasses
import json
import typing
from typing import Any


def to_dict(cfg: Any) -> dict:
  """A nested dataclass as plain JSON-able dicts (tuples become lists)."""
  return json.loads(json.dumps(dataclasses.asdict(cfg)))


def from_dict(cls: type, data: dict) -> Any:
  """Rebuilds the frozen dataclass `cls` from `to_dict` output.

  Raises:
    ValueError: on a field `cls` does not have, naming it.
  """
  hints = typing.get_type_hints(cls)
  names = {f.name for f in dataclasses.fields(cls)}
  unknown = sorted(set(data) - names)
  if unknown:
    raise ValueError(f"unknown {cls.__name__} field(s) {', '.join(unknown)}")
  kwargs = {name: _coerce(hints[name], value) for name, value in data.items()}
  return cls(**kwargs)


def _coerce(hint: Any, value: Any) -> Any:
  if dataclasses.is_dataclass(hint) and isinstance(value, dict):
    return from_dict(hint, value)
  if typing.get_origin(hint) is tuple and isinstance(value, list):
    return tuple(value)
  return value


def save(cfg: Any, path: str) -> None:
  """Writes `cfg` as indented JSON to `path` (atomically: a temp file renamed over it)."""
  import os
  tmp = f"{path}.tmp"
  with open(tmp, "w") as f:
    json.dump(to_dict(cfg), f, indent=2, sort_keys=True)
    f.write("\n")
  os.replace(tmp, path)


def load(cls: type, path: str) -> Any:
  """Reads a config written by `save`."""
  with open(path) as f:
    return from_dict(cls, json.load(f))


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
