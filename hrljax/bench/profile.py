"""Where a profiled call's device time goes, by the named scopes of our code.

`jax.profiler.trace(..., create_perfetto_trace=True)` writes a Chrome-format trace whose kernel
events name the HLO instruction they ran (`args.hlo_op`); the compiled executable's HLO text
gives each instruction the name stack it was traced under (`metadata={op_name=...}`), which
holds our `jax.named_scope`s (`rollout`, `env_step`, `physics`, `rays`, `ll_ppo`, ...). Summing
the kernels' durations by the chain of our scope names in their op_name answers "where does the
time go" without TensorBoard.

On a GPU, kernels that XLA runs inside a command buffer may come without an HLO op and are then
left out (an H100 profile attributed 7-12% of a call so); `hrljax.bench.timing` reports the
share of the call the table covers, and `experiments/gpu_profile.sh` profiles with command
buffers off. Then every kernel carries its op, and the table's shares are of kernel time; the
call itself runs slower (on an H100 the Ant's env step took 2.4x as long, the kernels covering
40% of it: the rest, most likely, the GPU waiting between launches).
"""

from __future__ import annotations

import collections
import glob
import gzip
import json
import os
import re

SCOPES = ("rollout", "ll_act", "env_step", "physics", "kinematics", "auto_reset", "rays",
          "minimap", "restart", "hl_act", "ll_ppo", "hl_ppo")
"""The named scopes of the env, the rollout and the training step, outermost first."""

_INSTRUCTION = re.compile(r'^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=\s*.*?\s([\w\-]+)\(.*?'
                          r'op_name="([^"]*)"')
_CONTAINERS = ("while", "conditional", "call")
"""Opcodes whose events enclose their body's kernels (on the CPU); counted through the body."""


_TRANSFORM = re.compile(r"^[\w]+\((.*)\)$")


def _unwrap(part: str) -> str:
  """A name-stack entry without its transformations: "vmap(rays)", "transpose(jvp(x))" -> the
  scope name inside."""
  while (m := _TRANSFORM.match(part)) is not None:
    part = m.group(1)
  return part


def op_scopes(hlo_text: str) -> tuple[dict[str, str], set[str]]:
  """Maps each instruction of compiled HLO text to the chain of our scopes it was traced in.

  Args:
    hlo_text: `compiled.as_text()`.

  Returns:
    (instruction name -> "rollout/env_step/physics"-style chain, "" when outside all of
    them; the names of container instructions, whose time is their body's).
  """
  scopes, containers = {}, set()
  for line in hlo_text.splitlines():
    m = _INSTRUCTION.match(line)
    if m is None:
      continue
    name, opcode, op_name = m.groups()
    scopes[name] = "/".join(p for p in map(_unwrap, op_name.split("/")) if p in SCOPES)
    if opcode in _CONTAINERS:
      containers.add(name)
  return scopes, containers


def _trace_events(trace_dir: str) -> list[dict]:
  paths = sorted(glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"),
                           recursive=True))
  if not paths:
    raise FileNotFoundError(f"no perfetto_trace.json.gz under {trace_dir}")
  with gzip.open(paths[-1], "rt") as f:
    trace = json.load(f)
  return trace["traceEvents"] if isinstance(trace, dict) else trace


def _device_pids(events: list[dict]) -> set:
  """The trace's GPU/TPU device processes (empty on a CPU trace)."""
  return {e["pid"] for e in events
          if e.get("ph") == "M" and e.get("name") == "process_name"
          and re.search(r"/device:(GPU|TPU)", str(e.get("args", {}).get("name", "")))}


def scope_times(trace_dir: str, hlo_text: str, calls: int) -> dict[str, float]:
  """Device seconds per call by scope chain, largest first.

  Args:
    trace_dir: the folder given to `jax.profiler.trace`.
    hlo_text: the profiled executable's `compiled.as_text()`.
    calls: how many calls the trace holds (the sums are divided by it).

  Returns:
    {"rollout/env_step/physics": seconds per call, ..., "(outside our scopes)": ...}; kernels
    of the executable only (other executables' and host events are left out).
  """
  scopes, containers = op_scopes(hlo_text)
  module = re.match(r"\s*HloModule\s+([\w.\-]+)", hlo_text)
  events = _trace_events(trace_dir)
  devices = _device_pids(events)
  totals = collections.Counter()
  for e in events:
    args = e.get("args") or {}
    op = args.get("hlo_op")
    if e.get("ph") != "X" or op is None or op in containers or op not in scopes:
      continue
    if module and args.get("hlo_module") not in (None, module.group(1)):
      continue
    if devices and e["pid"] not in devices:
      continue
    totals[scopes[op] or "(outside our scopes)"] += e["dur"] * 1e-6 / calls
  return dict(totals.most_common())


def format_times(times: dict[str, float]) -> str:
  """A table of `scope_times`, milliseconds per call and share of the total."""
  total = sum(times.values()) or 1.0
  rows = [f"{'scope':<44} {'ms/call':>9} {'share':>6}"]
  rows += [f"{k:<44} {v * 1e3:>9.3f} {v / total:>6.1%}" for k, v in times.items()]
  return "\n".join(rows + [f"{'total':<44} {total * 1e3:>9.3f}"])
