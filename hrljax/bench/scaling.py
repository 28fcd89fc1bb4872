"""(c) over several devices (`--devices N`): env steps/s per device and scaling efficiency.

At each number of envs E (the global batch), the training step is measured twice in one
process: today's one-device step at E / N envs (the share of one device), and the step placed
on a mesh of N devices at E envs (`hrljax.run.devices`, split by env). The efficiency is the
mesh's env steps/s per device over the one device's: 1.0 when N devices together go N times
as fast as one with its share of the batch. With N = 1 the mesh has one device: the placed
step (explicit shardings on a one-device mesh) against today's at the same E, i.e. what the
sharding machinery itself costs. On a CPU whose devices are forced
(`--xla_force_host_platform_device_count`) the devices share the same cores: the figures only
show that it runs.
"""

from __future__ import annotations

import dataclasses
import json
import time

import jax
import numpy as np
from jax.sharding import Mesh

from hrljax.bench.report import Result
from hrljax.bench.timing import measure
from hrljax.hrl.population import Population
from hrljax.hrl.trainer import make_train
from hrljax.run import configio, devices
from hrljax.run.loop import member_keys


@dataclasses.dataclass(frozen=True)
class ScalingRow:
  """(c) at E envs on N devices against one device at E / N.

  Attributes:
    devices: N.
    one: (c) on one device, today's step, at E / N envs.
    many: (c) placed on the N-device mesh at E envs (`result.num_envs` is E).
  """

  devices: int
  one: Result
  many: Result

  @property
  def per_device_steps_per_s(self) -> float | None:
    """The mesh's env steps per second over N."""
    sps = self.many.env_steps_per_s
    return None if sps is None else sps / self.devices

  @property
  def efficiency(self) -> float | None:
    """Env steps/s per device on the mesh over those of one device at its share."""
    per, one = self.per_device_steps_per_s, self.one.env_steps_per_s
    return None if per is None or not one else per / one


def mesh_of(count: int) -> devices.Placement:
  """The env-split placement on this process's first `count` devices (one device included,
  which `devices.placement` would leave unplaced)."""
  return devices.Placement(mesh=Mesh(np.array(jax.local_devices()[:count]), (devices.MESH_AXIS,)))


def measure_placed(bench, count: int, num_envs: int) -> Result:
  """(c) of a population of one at `num_envs` envs on a mesh of `count` devices; `bench` is a
  `hrljax.bench.cli.Bench`."""
  from hrljax.bench.cli import train_config
  tcfg = train_config(bench.cfg, num_envs, members=1)
  fns = devices.jit(Population(make_train(tcfg), 1), mesh_of(count))
  t = time.perf_counter()
  state = jax.block_until_ready(fns.init(member_keys(tcfg.member_seeds)))
  init_s = time.perf_counter() - t
  timing, _ = measure(fns.update, state, bench.cfg.reps, label="placed_update",
                      lock_path=bench.cfg.timing_lock)
  return Result("c", num_envs, tcfg.steps_per_update, bench.substeps, timing,
                note=f"one call = one update of {num_envs} envs split over {count} device(s) "
                     f"(hrljax.run.devices, env axis); init (compile and run) {init_s:.3g} s, "
                     f"not counted")


def row(bench, count: int, num_envs: int) -> ScalingRow:
  """Measures one `ScalingRow` (`num_envs` must be a multiple of `count`)."""
  one = bench.population(1, num_envs // count).result
  return ScalingRow(devices=count, one=one, many=measure_placed(bench, count, num_envs))


def _num(x: float | None, fmt: str) -> str:
  return "-" if x is None else format(x, fmt)


def lines(rows: list[ScalingRow], backend: str) -> list[str]:
  """The markdown table of `rows`."""
  out = ["", "## (c) over several devices", "",
         "| devices | envs (global) | 1 device at envs / N, env steps/s | N devices, env steps/s "
         "| per device | scaling efficiency |", "|---|---|---|---|---|---|"]
  for r in rows:
    out.append(f"| {r.devices} | {r.many.num_envs} | {_num(r.one.env_steps_per_s, ',.0f')} | "
               f"{_num(r.many.env_steps_per_s, ',.0f')} | "
               f"{_num(r.per_device_steps_per_s, ',.0f')} | {_num(r.efficiency, '.3f')} |")
  if backend == "cpu":
    out += ["", "CPU: forced host devices share the same cores; these figures only check that "
            "the placed step runs, they claim no speed."]
  return out


def to_json(r: ScalingRow) -> dict:
  """One row as JSON."""
  rate = lambda res: {"num_envs": res.num_envs, "env_steps_per_s": res.env_steps_per_s,
                      "median_s": None if res.timing is None else res.timing.median_s,
                      "compile_s": None if res.timing is None else res.timing.compile_s,
                      "skipped": res.skipped, "note": res.note}
  return {"devices": r.devices, "one_device": rate(r.one), "placed": rate(r.many),
          "per_device_steps_per_s": r.per_device_steps_per_s, "efficiency": r.efficiency}


def write(prefix: str, rows: list[ScalingRow], backend: str) -> str:
  """Writes `<prefix>-devices.json` and `.md` (atomically); returns the JSON's path."""
  path = f"{prefix}-devices.json"
  configio.write_atomic(path, json.dumps({"backend": backend,
                                          "rows": [to_json(r) for r in rows]}, indent=2) + "\n")
  configio.write_atomic(f"{prefix}-devices.md", "\n".join(lines(rows, backend)) + "\n")
  return path
