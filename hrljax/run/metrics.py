"""What a run records: one JSON line per member and update and per member and evaluation in
`metrics.jsonl`, the same scalars in TensorBoard (one folder per member), and a tqdm progress
bar with steps, steps/s, return, success and ETA; and what the records say per member and over
a population (first env steps at a success level, aggregates)."""

from __future__ import annotations

import json
import os
from typing import Any

import jax
import numpy as np
import tqdm
from tensorboardX import SummaryWriter

METRICS_FILE = "metrics.jsonl"


def flat_scalars(tree: Any, prefix: str = "") -> dict[str, float]:
  """Scalar leaves of a pytree as {'a/b': float}, named by their attribute paths."""
  out = {}
  for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
    name = "/".join(str(getattr(p, "name", getattr(p, "key", p))) for p in path)
    out[prefix + name] = float(np.asarray(leaf))
  return out


LEVELS = (0.5, 0.8, 0.9)
"""Held-out success levels whose first env step every summary reports (80%: the level the ant
studies are judged at, the paper's and issues 18-19's)."""


def read(run_dir: str) -> list[dict]:
  """Every complete record of a run's metrics file (empty when there is none). A last line
  without its newline is a record whose append was cut short (the process was killed): it is
  left out.

  Raises:
    ValueError: naming the file and line, when a complete line is not a JSON record.
  """
  path = os.path.join(run_dir, METRICS_FILE)
  if not os.path.exists(path):
    return []
  with open(path) as f:
    complete = f.read().split("\n")[:-1]
  records = []
  for number, line in enumerate(complete, start=1):
    if line.strip():
      try:
        records.append(json.loads(line))
      except ValueError as e:
        raise ValueError(f"{path} line {number} is not a JSON record ({e})") from e
  return records


def member_of(record: dict) -> int:
  """A record's population member (records of single-seed runs before populations: 0)."""
  return record.get("member", 0)


def evals(records: list[dict], member: int) -> list[dict]:
  """One member's evaluation records, in order."""
  return [r for r in records if r["kind"] == "eval" and member_of(r) == member]


def members(records: list[dict]) -> list[int]:
  """The member indices that have records."""
  return sorted({member_of(r) for r in records})


def first_reaching(records: list[dict], level: float) -> int | None:
  """The env steps of the first evaluation record with success >= `level` (None: never)."""
  return next((r["env_steps"] for r in records if r["success"] >= level), None)


FINAL_FIELDS = ("return", "success", "length", "x_reached", "fall_share", "guide_per_block",
                "subgoal_entropy", "non_east_share", "rule_agreement")
"""What a member summary keeps of its last evaluation: each field its record has (the share of
episodes ended by a fall: runs since it was recorded; the HL's subgoal entropy, non-east share
and rule agreement: HL runs since each was recorded);
`aggregate` gives each over members as `final_<field>`."""


def member_summaries(records: list[dict], seeds: tuple[int, ...]) -> list[dict[str, Any]]:
  """Per member: its seed, the first env steps at each of `LEVELS` and its last evaluation
  (`FINAL_FIELDS`, those its record has)."""
  out = []
  for i, seed in enumerate(seeds):
    ev = evals(records, i)
    row = {"member": i, "seed": seed}
    row.update({f"steps_to_{round(100 * lv)}": first_reaching(ev, lv) for lv in LEVELS})
    row["final_eval"] = ({k: ev[-1][k] for k in FINAL_FIELDS if k in ev[-1]} if ev else {})
    out.append(row)
  return out


def _stats(values: list[float]) -> dict[str, float | None]:
  if not values:
    return {"mean": None, "std": None, "min": None, "max": None}
  a = np.asarray(values, dtype=float)
  return {"mean": float(a.mean()), "std": float(a.std()), "min": float(a.min()),
          "max": float(a.max())}


def aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
  """Mean, std, min and max over members of each of the last evaluation's `FINAL_FIELDS`
  (over the members that recorded it) and of the first env steps at each of `LEVELS` (over the
  members that reached it; `reached` counts them)."""
  out = {"members": len(rows)}
  for name in FINAL_FIELDS:
    out[f"final_{name}"] = _stats([r["final_eval"][name] for r in rows
                                   if name in r["final_eval"]])
  for lv in LEVELS:
    key = f"steps_to_{round(100 * lv)}"
    reached = [r[key] for r in rows if r[key] is not None]
    out[key] = {**_stats(reached), "reached": len(reached)}
  return out


def mean_of(scalars: list[dict[str, float]]) -> dict[str, float]:
  """The member mean of each field of per-member scalar dicts (empty dicts are left out)."""
  present = [s for s in scalars if s]
  if not present:
    return {}
  return {k: float(np.mean([s[k] for s in present])) for k in present[0]}


class MetricsLog:
  """Appends records to `metrics.jsonl` and TensorBoard (`tensorboard/member-<i>/`, so that
  TensorBoard overlays the members); on resume from update `start`, drops the records of
  later updates (written after the checkpoint that is resumed)."""

  def __init__(self, run_dir: str, start: int, size: int = 1):
    self.path = os.path.join(run_dir, METRICS_FILE)
    kept = [r for r in read(run_dir) if r["update"] <= start]
    tmp = self.path + ".tmp"
    with open(tmp, "w") as f:
      f.writelines(json.dumps(r) + "\n" for r in kept)
    os.replace(tmp, self.path)
    self._file = open(self.path, "a")
    self._tb = [SummaryWriter(os.path.join(run_dir, "tensorboard", f"member-{i}"),
                              purge_step=start + 1) for i in range(size)]

  def write(self, kind: str, update: int, env_steps: int, scalars: dict[str, float],
            member: int = 0) -> None:
    """One record of `kind` ('train' or 'eval') for population member `member`."""
    record = {"kind": kind, "update": update, "env_steps": env_steps, "member": member,
              **scalars}
    self._file.write(json.dumps(record) + "\n")
    self._file.flush()
    for name, value in scalars.items():
      if np.isfinite(value):
        self._tb[member].add_scalar(f"{kind}/{name}", value, env_steps)

  def close(self) -> None:
    self._file.close()
    for tb in self._tb:
      tb.close()


class NoLog:
  """A `MetricsLog` that records nothing: what the processes but the first of a multi-process
  run (`hrljax.run.devices`) write to."""

  def write(self, kind: str, update: int, env_steps: int, scalars: dict[str, float],
            member: int = 0) -> None:
    """Drops the record."""

  def close(self) -> None:
    """Nothing to close."""


class Progress:
  """A tqdm bar over env steps showing steps/s, ETA, recent episode return and success."""

  def __init__(self, total: int, initial: int, desc: str):
    self._bar = tqdm.tqdm(total=total, initial=initial, desc=desc, unit="step",
                          unit_scale=True, dynamic_ncols=True, mininterval=5.0,
                          smoothing=0.1)

  def advance(self, steps: int, **postfix: float | str) -> None:
    self._bar.set_postfix({k: (f"{v:.3g}" if isinstance(v, float) else v)
                           for k, v in postfix.items()}, refresh=False)
    self._bar.update(steps)

  def write(self, line: str) -> None:
    self._bar.write(line)

  def close(self) -> None:
    self._bar.close()
