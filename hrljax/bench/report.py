"""Results of a benchmark run: ratios against the targets, JSON and a markdown table.

Everything here is a pure function of the measured numbers, so it is tested with hand values.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
from typing import Any

import numpy as np

from hrljax.bench.config import (PART_LABELS, PARTS, POPULATION_TARGET_SIZE, POPULATION_TARGETS,
                                 TARGET_MIN_ENVS, TARGETS, PopulationTarget, Target)
from hrljax.bench.timing import Timing
from hrljax.run import configio


@dataclasses.dataclass(frozen=True)
class Result:
  """One part measured at one number of envs.

  Attributes:
    part: one of `PARTS`.
    num_envs: parallel envs.
    env_steps_per_call: env steps (control steps over all envs) of one timed call.
    n_substeps: physics steps per env step.
    timing: the timing; None when the part was skipped.
    skipped: why the part was skipped, else None.
    note: anything the reader of this row must know.
  """

  part: str
  num_envs: int
  env_steps_per_call: int
  n_substeps: int
  timing: Timing | None = None
  skipped: str | None = None
  note: str = ""

  @property
  def env_steps_per_s(self) -> float | None:
    """Env steps per second at the median call time."""
    return None if self.timing is None else self.env_steps_per_call / self.timing.median_s

  @property
  def physics_steps_per_s(self) -> float | None:
    """Physics steps per second: env steps/s times substeps."""
    sps = self.env_steps_per_s
    return None if sps is None else sps * self.n_substeps


@dataclasses.dataclass(frozen=True)
class Ratio:
  """A throughput ratio at one number of envs, against its target.

  Attributes:
    target: the ratio and its minimum.
    num_envs: parallel envs.
    value: num's env steps/s over den's.
    info_only: why the ratio is information here rather than a target ("" where the target
      applies: one GPU at `TARGET_MIN_ENVS` envs or more, a body the target is set for).
  """

  target: Target
  num_envs: int
  value: float
  info_only: str = ""

  @property
  def applies(self) -> bool:
    """Whether the target applies here."""
    return not self.info_only

  @property
  def passed(self) -> bool:
    """Whether the ratio reaches the target."""
    return self.value >= self.target.minimum


@dataclasses.dataclass(frozen=True)
class PopulationRow:
  """(c) for a population: `Population(trainer, size).update`, `size` members of
  `result.num_envs` envs each.

  Attributes:
    size: members P.
    result: part 'c' at E = `result.num_envs` envs per member; its env steps per call are
      P x E x unroll_length (all members), so its env steps/s are the population's.
    peak_bytes: the device's peak bytes in use after the row's timed calls
      (`memory_stats()['peak_bytes_in_use']`: the process's peak so far; rows run in increasing
      P), None where the backend reports none (CPU).
  """

  size: int
  result: Result
  peak_bytes: int | None = None

  @property
  def per_member_steps_per_s(self) -> float | None:
    """Env steps per second of one member."""
    sps = self.result.env_steps_per_s
    return None if sps is None else sps / self.size

  @property
  def memory_per_member(self) -> float | None:
    """Bytes of XLA's memory analysis of the compiled update, over P."""
    t = self.result.timing
    return None if t is None or t.memory is None else t.memory.total / self.size

  @property
  def peak_per_member(self) -> float | None:
    """Peak device bytes in use, over P."""
    return None if self.peak_bytes is None else self.peak_bytes / self.size


@dataclasses.dataclass(frozen=True)
class PopulationSearch:
  """The largest population whose (c) ran at `num_envs` envs per member.

  Attributes:
    num_envs: envs per member E.
    largest: the largest P that ran, None if the first try failed.
    next_size: the P after `largest`: it failed, or it is past the search's limit.
    stopped: why the doubling of P stopped: the failure of `next_size` (out of memory, say),
      or that it is past the limit.
    bytes_limit: the device bytes jax may use (`memory_stats()['bytes_limit']`), None where
      the backend reports none.
  """

  num_envs: int
  largest: int | None
  next_size: int
  stopped: str
  bytes_limit: int | None = None


@dataclasses.dataclass(frozen=True)
class PopulationRatio:
  """A figure of the population of `size` over that of one, at `num_envs` envs per member.

  Attributes:
    target: the figure and its bound.
    size: P of the numerator.
    num_envs: envs per member.
    value: the ratio.
    info_only: why the bound is information here ("" where it applies: P =
      `POPULATION_TARGET_SIZE` on a GPU).
  """

  target: PopulationTarget
  size: int
  num_envs: int
  value: float
  info_only: str = ""

  @property
  def passed(self) -> bool:
    """Whether the ratio keeps the bound."""
    return self.target.passes(self.value)


def _population_info(size: int, backend: str) -> str:
  """Why the population targets are information for P = `size` on `backend` ("" if not)."""
  if size != POPULATION_TARGET_SIZE:
    return f"target is for P = {POPULATION_TARGET_SIZE}"
  return "" if backend == "gpu" else "target is for one GPU"


def _figure(r: Result, metric: str) -> float:
  return r.env_steps_per_s if metric == "env_steps_per_s" else r.timing.compile_s


def population_ratios(rows: list[PopulationRow], backend: str) -> list[PopulationRatio]:
  """Every P > 1 over P = 1 at the same envs per member, for each of `POPULATION_TARGETS`."""
  timed = {(r.result.num_envs, r.size): r.result for r in rows if r.result.timing is not None}
  return [PopulationRatio(target=t, size=size, num_envs=n,
                          value=_figure(r, t.metric) / _figure(timed[(n, 1)], t.metric),
                          info_only=_population_info(size, backend))
          for (n, size), r in sorted(timed.items()) if size > 1 and (n, 1) in timed
          for t in POPULATION_TARGETS]


@dataclasses.dataclass(frozen=True)
class Meta:
  """Where and how the numbers were measured.

  Attributes:
    date: ISO date and time of the run.
    backend: jax's default backend ('cpu', 'gpu', ...).
    device_kind: `jax.devices()[0].device_kind`.
    device_count: devices jax sees (the benchmark uses the first one).
    versions: package name -> version (jax, jaxlib, mujoco, mujoco-mjx, brax).
    body: the walker.
    config: the resolved `BenchConfig` and the training config of (c) and (d), as JSON values.
    notes: what is timed and how the networks compare, one line each.
  """

  date: str
  backend: str
  device_kind: str
  device_count: int
  versions: dict[str, str]
  body: str
  config: dict[str, Any]
  notes: tuple[str, ...] = ()


def _info_only(t: Target, num_envs: int, backend: str, body: str) -> str:
  """Why target `t` is information only for this run ("" where it applies)."""
  if not body.startswith(t.body_prefix):
    return f"target is for {t.body_prefix} bodies"
  if backend != "gpu" or num_envs < TARGET_MIN_ENVS:
    return f"target is for one GPU at >= {TARGET_MIN_ENVS} envs"
  return ""


def compute_ratios(results: list[Result], backend: str, body: str) -> list[Ratio]:
  """Every target ratio whose two parts were measured at the same number of envs."""
  sps = {(r.part, r.num_envs): r.env_steps_per_s for r in results
         if r.env_steps_per_s is not None}
  out = []
  for n in sorted({r.num_envs for r in results}):
    for t in TARGETS:
      if (t.num, n) in sps and (t.den, n) in sps:
        out.append(Ratio(target=t, num_envs=n, value=sps[(t.num, n)] / sps[(t.den, n)],
                         info_only=_info_only(t, n, backend, body)))
  return out


def _result_json(r: Result) -> dict[str, Any]:
  t = r.timing
  return dict(
      part=r.part, label=PART_LABELS[r.part], num_envs=r.num_envs,
      env_steps_per_call=r.env_steps_per_call, n_substeps=r.n_substeps,
      env_steps_per_s=r.env_steps_per_s, physics_steps_per_s=r.physics_steps_per_s,
      median_s=None if t is None else t.median_s, times_s=None if t is None else list(t.times_s),
      compile_s=None if t is None else t.compile_s,
      recompiled=None if t is None else t.recompiled,
      memory_bytes=None if t is None or t.memory is None else
      dict(dataclasses.asdict(t.memory), total=t.memory.total),
      skipped=r.skipped, note=r.note)


def _ratio_json(r: Ratio) -> dict[str, Any]:
  return dict(name=r.target.name, num_envs=r.num_envs, value=r.value,
              minimum=r.target.minimum, passed=r.passed, applies=r.applies)


def _population_json(row: PopulationRow) -> dict[str, Any]:
  return dict(_result_json(row.result), members=row.size,
              env_steps_per_s_per_member=row.per_member_steps_per_s,
              memory_bytes_per_member=row.memory_per_member, peak_bytes=row.peak_bytes,
              peak_bytes_per_member=row.peak_per_member)


def _population_ratio_json(r: PopulationRatio) -> dict[str, Any]:
  return dict(metric=r.target.metric, members=r.size, num_envs=r.num_envs, value=r.value,
              bound=r.target.bound, at_most=r.target.at_most, passed=r.passed,
              applies=not r.info_only)


def report_json(meta: Meta, results: list[Result], populations: list[PopulationRow] = (),
                searches: list[PopulationSearch] = ()) -> dict[str, Any]:
  """The whole report as JSON values: meta, one entry per result, the ratios, and the
  population rows, their ratios and searches (empty lists where none were measured)."""
  return dict(meta=dataclasses.asdict(meta), results=[_result_json(r) for r in results],
              ratios=[_ratio_json(r) for r in compute_ratios(results, meta.backend, meta.body)],
              populations=[_population_json(r) for r in populations],
              population_ratios=[_population_ratio_json(r)
                                 for r in population_ratios(populations, meta.backend)],
              population_searches=[dataclasses.asdict(s) for s in searches])


def _num(x: float | None, digits: int = 3) -> str:
  """A number with `digits` significant digits and thousands separators; '-' for None."""
  if x is None:
    return "-"
  if abs(x) >= 10 ** digits:
    return f"{x:,.0f}"
  return f"{float(f'{x:.{digits}g}'):,g}"


def _ratio_label(t: Target) -> str:
  name = lambda p: "floor" if p == "floor" else f"({p})"
  return f"{name(t.num)}/{name(t.den)}"


def _verdict(passed: bool, info_only: str) -> str:
  return ("PASS" if passed else "MISS") + (f" (info: {info_only})" if info_only else "")


def _mib(x: float | None) -> str:
  return _num(None if x is None else x / 2 ** 20)


def _results_lines(meta: Meta, results: list[Result]) -> list[str]:
  """The throughput table and the ratio table of the parts."""
  lines = ["", "| envs | part | env steps/s | physics steps/s | s / call | env steps / call "
           "| compile s | memory MiB |",
           "|---:|---|---:|---:|---:|---:|---:|---:|"]
  order = {p: i for i, p in enumerate(PARTS)}
  for r in sorted(results, key=lambda r: (r.num_envs, order[r.part])):
    t = r.timing
    if t is None:
      lines.append(f"| {r.num_envs} | {PART_LABELS[r.part]} | skipped: {r.skipped} "
                   "| | | | | |")
      continue
    lines.append(
        f"| {r.num_envs} | {PART_LABELS[r.part]} | {_num(r.env_steps_per_s)} "
        f"| {_num(r.physics_steps_per_s)} | {_num(t.median_s)} | {r.env_steps_per_call} "
        f"| {_num(t.compile_s)} | {_mib(None if t.memory is None else t.memory.total)} |")
  ratios = compute_ratios(results, meta.backend, meta.body)
  if ratios:
    lines += ["", "| envs | ratio | value | target | result |", "|---:|---|---:|---:|---|"]
    lines += [f"| {r.num_envs} | {_ratio_label(r.target)} | {r.value:.2f} "
              f"| >= {r.target.minimum:g} | {_verdict(r.passed, r.info_only)} |" for r in ratios]
  return lines


def _population_lines(meta: Meta, rows: list[PopulationRow],
                      searches: list[PopulationSearch]) -> list[str]:
  """The population table, its ratio table and the searches' outcomes."""
  lines = ["", f"{PART_LABELS['c']} of populations: P members x E envs each, in one jitted step",
           "", "| P | E | env steps / call | s / call | env steps/s | per member | compile s "
           "| XLA MiB / member | peak MiB | peak MiB / member |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
  for row in sorted(rows, key=lambda row: (row.result.num_envs, row.size)):
    r, t = row.result, row.result.timing
    if t is None:
      lines.append(f"| {row.size} | {r.num_envs} | skipped: {r.skipped} | | | | | | | |")
      continue
    lines.append(
        f"| {row.size} | {r.num_envs} | {r.env_steps_per_call} | {_num(t.median_s)} "
        f"| {_num(r.env_steps_per_s)} | {_num(row.per_member_steps_per_s)} "
        f"| {_num(t.compile_s)} | {_mib(row.memory_per_member)} | {_mib(row.peak_bytes)} "
        f"| {_mib(row.peak_per_member)} |")
  ratios = population_ratios(rows, meta.backend)
  if ratios:
    label = {"env_steps_per_s": "env steps/s", "compile_s": "compile s"}
    lines += ["", "| E | ratio | value | target | result |", "|---:|---|---:|---:|---|"]
    lines += [f"| {r.num_envs} | {label[r.target.metric]} P={r.size} / P=1 | {r.value:.2f} "
              f"| {'<=' if r.target.at_most else '>='} {r.target.bound:g} "
              f"| {_verdict(r.passed, r.info_only)} |" for r in ratios]
  for s in searches:
    fitted = ("no population" if s.largest is None else
              f"P = {s.largest} ({s.largest * s.num_envs:,} envs)")
    limit = "" if s.bytes_limit is None else f"; jax may use {_mib(s.bytes_limit)} MiB"
    lines += ["", f"Largest population at E = {s.num_envs}: {fitted} ran; then {s.stopped}"
              f"{limit}."]
  return lines


def markdown(meta: Meta, results: list[Result], populations: list[PopulationRow] = (),
             searches: list[PopulationSearch] = ()) -> str:
  """The report as markdown: a header, the throughput and ratio tables of the parts and of the
  populations (each where measured), the notes."""
  v = meta.versions
  cfg = meta.config.get("bench", {})
  lines = [f"# hrljax benchmark: {meta.body} on {meta.device_kind} ({meta.backend}), {meta.date}",
           "",
           f"jax {v.get('jax')}, mujoco {v.get('mujoco')}, mujoco-mjx {v.get('mujoco-mjx')}, "
           f"brax {v.get('brax')}; arena {cfg.get('arena')}, physics {cfg.get('physics', 'jax')}; "
           f"median of {cfg.get('reps')} timed calls after 2 warm-up calls; one env step = one "
           "0.05 s control step."]
  if results or not populations:
    lines += _results_lines(meta, results)
  if populations:
    lines += _population_lines(meta, populations, searches)
  notes = list(meta.notes) + [f"{PART_LABELS[r.part]} at {r.num_envs} envs: {r.note}"
                              for r in results if r.note]
  notes += [f"{PART_LABELS['c']}, P = {row.size} x {row.result.num_envs} envs: {row.result.note}"
            for row in populations if row.result.note]
  if notes:
    lines += [""] + [f"- {n}" for n in notes]
  return "\n".join(lines) + "\n"


def default_prefix(body: str, device_kind: str, date: str) -> str:
  """results/bench-<body>-<device kind>-<date>, the device kind and date made file-name safe."""
  slug = lambda s: re.sub(r"[^a-z0-9]+", "-", s.lower()).strip("-")
  return os.path.join("results", f"bench-{slug(body)}-{slug(device_kind)}-{slug(date)}")


def stem(prefix: str) -> str:
  """`--out`'s prefix without a `.json` or `.md` a user may have given it."""
  return re.sub(r"\.(json|md)$", "", prefix)


def write(prefix: str, meta: Meta, results: list[Result], populations: list[PopulationRow] = (),
          searches: list[PopulationSearch] = ()) -> tuple[str, str]:
  """Writes `<prefix>.json` and `<prefix>.md` (each atomically); returns their paths."""
  prefix = stem(prefix)
  os.makedirs(os.path.dirname(prefix) or ".", exist_ok=True)
  paths = (prefix + ".json", prefix + ".md")
  texts = (json.dumps(report_json(meta, results, populations, searches), indent=2,
                      default=_json_default) + "\n",
           markdown(meta, results, populations, searches))
  for path, text in zip(paths, texts):
    configio.write_atomic(path, text)
  return paths


def _json_default(x: Any) -> Any:
  if isinstance(x, (np.integer, np.floating)):
    return x.item()
  if isinstance(x, tuple):
    return list(x)
  raise TypeError(f"cannot write {type(x).__name__} as JSON")
