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

from hrljax.bench.config import PART_LABELS, PARTS, TARGET_MIN_ENVS, TARGETS, Target
from hrljax.bench.timing import Timing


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


def report_json(meta: Meta, results: list[Result]) -> dict[str, Any]:
  """The whole report as JSON values: meta, one entry per result, the ratios."""
  return dict(meta=dataclasses.asdict(meta), results=[_result_json(r) for r in results],
              ratios=[_ratio_json(r) for r in compute_ratios(results, meta.backend, meta.body)])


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


def markdown(meta: Meta, results: list[Result]) -> str:
  """The report as markdown: a header, the throughput table, the ratio table, the notes."""
  v = meta.versions
  cfg = meta.config.get("bench", {})
  lines = [f"# hrljax benchmark: {meta.body} on {meta.device_kind} ({meta.backend}), {meta.date}",
           "",
           f"jax {v.get('jax')}, mujoco {v.get('mujoco')}, mujoco-mjx {v.get('mujoco-mjx')}, "
           f"brax {v.get('brax')}; arena {cfg.get('arena')}; median of {cfg.get('reps')} timed "
           "calls after 2 warm-up calls; one env step = one 0.05 s control step.",
           "",
           "| envs | part | env steps/s | physics steps/s | s / call | env steps / call "
           "| compile s | memory MiB |",
           "|---:|---|---:|---:|---:|---:|---:|---:|"]
  order = {p: i for i, p in enumerate(PARTS)}
  for r in sorted(results, key=lambda r: (r.num_envs, order[r.part])):
    t = r.timing
    if t is None:
      lines.append(f"| {r.num_envs} | {PART_LABELS[r.part]} | skipped: {r.skipped} "
                   "| | | | | |")
      continue
    mem = None if t.memory is None else t.memory.total / 2 ** 20
    lines.append(
        f"| {r.num_envs} | {PART_LABELS[r.part]} | {_num(r.env_steps_per_s)} "
        f"| {_num(r.physics_steps_per_s)} | {_num(t.median_s)} | {r.env_steps_per_call} "
        f"| {_num(t.compile_s)} | {_num(mem)} |")
  ratios = compute_ratios(results, meta.backend, meta.body)
  if ratios:
    lines += ["", "| envs | ratio | value | target | result |", "|---:|---|---:|---:|---|"]
    for r in ratios:
      verdict = "PASS" if r.passed else "MISS"
      if r.info_only:
        verdict += f" (info: {r.info_only})"
      lines.append(f"| {r.num_envs} | {_ratio_label(r.target)} | {r.value:.2f} "
                   f"| >= {r.target.minimum:g} | {verdict} |")
  notes = list(meta.notes) + [f"{PART_LABELS[r.part]} at {r.num_envs} envs: {r.note}"
                              for r in results if r.note]
  if notes:
    lines += [""] + [f"- {n}" for n in notes]
  return "\n".join(lines) + "\n"


def default_prefix(body: str, device_kind: str, date: str) -> str:
  """results/bench-<body>-<device kind>-<date>, the device kind and date made file-name safe."""
  slug = lambda s: re.sub(r"[^a-z0-9]+", "-", s.lower()).strip("-")
  return os.path.join("results", f"bench-{slug(body)}-{slug(device_kind)}-{slug(date)}")


def write(prefix: str, meta: Meta, results: list[Result]) -> tuple[str, str]:
  """Writes `<prefix>.json` and `<prefix>.md` (each atomically); returns their paths."""
  prefix = re.sub(r"\.(json|md)$", "", prefix)
  os.makedirs(os.path.dirname(prefix) or ".", exist_ok=True)
  paths = (prefix + ".json", prefix + ".md")
  texts = (json.dumps(report_json(meta, results), indent=2, default=_json_default) + "\n",
           markdown(meta, results))
  for path, text in zip(paths, texts):
    with open(path + ".tmp", "w") as f:
      f.write(text)
    os.replace(path + ".tmp", path)
  return paths


def _json_default(x: Any) -> Any:
  if isinstance(x, (np.integer, np.floating)):
    return x.item()
  if isinstance(x, tuple):
    return list(x)
  raise TypeError(f"cannot write {type(x).__name__} as JSON")
