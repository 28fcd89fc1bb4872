"""Where a run ran: package versions and the host's CPU, for summaries and bench reports.

XLA compiles for the instruction set of the CPU it runs on, so one config with one code and
package version can train differently on two CPU hosts (bitwise alike in two processes on one
host; see `experiments/determinism.py`): a summary names its host so that such runs can be told
apart.
"""

from __future__ import annotations

import importlib.metadata
import os
import platform

PACKAGES = ("jax", "jaxlib", "jax-cuda12-plugin", "jax-cuda13-plugin", "mujoco", "mujoco-mjx",
            "brax", "flax", "optax")
"""The distributions a report names, those installed."""
SIMD = ("avx512f", "avx2", "avx", "sse4_2", "asimd", "neon")
"""CPU vector extensions, widest first (x86, then ARM), as /proc/cpuinfo names them."""
CPUINFO = "/proc/cpuinfo"


def versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
  """The version of each installed distribution of `packages`, by name."""
  out = {}
  for name in packages:
    try:
      out[name] = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
      pass
  return out


def _cpuinfo(path: str) -> dict[str, str]:
  """The first value of every `key : value` line of a /proc/cpuinfo-style file ({} if none)."""
  out: dict[str, str] = {}
  try:
    with open(path) as f:
      for line in f:
        key, sep, value = line.partition(":")
        if sep:
          out.setdefault(key.strip().lower(), value.strip())
  except OSError:
    pass
  return out


def cpu(path: str = CPUINFO) -> dict[str, str]:
  """The host CPU's model name and its widest vector extension of `SIMD` ('-' where unknown)."""
  info = _cpuinfo(path)
  flags = set((info.get("flags") or info.get("features") or "").split())
  model = info.get("model name") or platform.processor() or platform.machine() or "-"
  return {"model": model, "simd": next((s for s in SIMD if s in flags), "-")}


def describe() -> dict[str, object]:
  """Package versions, Python, the CPU and its core count: what a summary records."""
  return {"versions": versions(), "python": platform.python_version(), "cpu": cpu(),
          "cpu_count": os.cpu_count()}
