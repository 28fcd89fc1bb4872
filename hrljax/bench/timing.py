"""Compiling and timing one jitted function whose output carry feeds its next call.

The method: copy the first carry into buffers of its own with weak types stripped, compile
ahead of time (the compile time is measured alone and the compiled executable gives its memory
analysis), call it twice to warm up, then time `reps` calls, each ended by `block_until_ready`;
the median is reported. Calls go to the compiled executable itself, so a carry whose types
drift can never silently recompile inside the timed calls: it would raise, and `measure`
compiles once more during the warm-up instead.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import sys
import time
import warnings
from typing import Any, Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.bench import profile


@dataclasses.dataclass(frozen=True)
class MemoryStats:
  """Device memory of a compiled function from XLA's memory analysis, in bytes.

  Attributes:
    argument: inputs.
    output: outputs.
    alias: outputs that reuse (donated) input buffers.
    temp: scratch buffers.
    code: generated code.
  """

  argument: int
  output: int
  alias: int
  temp: int
  code: int

  @property
  def total(self) -> int:
    """Peak bytes the call holds: arguments, outputs not aliased to them, and scratch."""
    return self.argument + self.output - self.alias + self.temp


@dataclasses.dataclass(frozen=True)
class Timing:
  """What `measure` found.

  Attributes:
    compile_s: seconds of lowering and compiling (both compiles if the carry's types drifted).
    times_s: seconds of each timed call.
    memory: the compiled function's memory, None where the backend gives no analysis.
    recompiled: whether the carry's types changed after the first call, forcing a second compile.
  """

  compile_s: float
  times_s: tuple[float, ...]
  memory: MemoryStats | None
  recompiled: bool = False

  @property
  def median_s(self) -> float:
    """Median seconds per call."""
    return float(np.median(self.times_s))


def own_buffers(tree: Any) -> Any:
  """`tree` with every leaf copied into a buffer of its own, strongly typed, same dtype.

  Donation needs the copy: a pytree built by `init` may hold one buffer in several leaves (XLA
  refuses to donate a buffer twice); the strong types keep the output carry's types equal to
  the input's (as Brax strips them).
  """
  def own(x):
    x = jnp.asarray(x)
    return jnp.array(x, copy=True).astype(x.dtype)
  return jax.tree.map(own, tree)


def memory_stats(compiled: jax.stages.Compiled) -> MemoryStats | None:
  """The memory analysis of `compiled`, or None where the backend has none."""
  try:
    m = compiled.memory_analysis()
  except (NotImplementedError, RuntimeError, jax.errors.JaxRuntimeError):
    return None
  if m is None:
    return None
  return MemoryStats(argument=int(m.argument_size_in_bytes), output=int(m.output_size_in_bytes),
                     alias=int(m.alias_size_in_bytes), temp=int(m.temp_size_in_bytes),
                     code=int(m.generated_code_size_in_bytes))


def _compile(jitted, carry) -> tuple[jax.stages.Compiled, float]:
  t = time.perf_counter()
  compiled = jitted.lower(carry).compile()
  return compiled, time.perf_counter() - t


def named(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
  """`fn` with its ops under `jax.named_scope(name)`: they carry the name in a profile."""

  def call(*args):
    with jax.named_scope(name):
      return fn(*args)

  return call


@contextlib.contextmanager
def exclusive(lock_path: str | None) -> Iterator[None]:
  """Holds an exclusive `flock` on `lock_path` for the block (nothing if None): benchmark
  processes sharing one device take it around their timed calls, so they time one at a time
  while the others compile."""
  if lock_path is None:
    yield
    return
  with open(lock_path, "a") as f:
    fcntl.flock(f, fcntl.LOCK_EX)
    try:
      yield
    finally:
      fcntl.flock(f, fcntl.LOCK_UN)


def measure(fn: Callable[[Any], tuple[Any, Any]], carry: Any, reps: int,
            profile_dir: str | None = None, label: str = "call",
            lock_path: str | None = None) -> tuple[Timing, Any]:
  """Compiles `fn`, warms it up twice, then times `reps` chained calls.

  Args:
    fn: `carry -> (carry, aux)`, jitted here with the carry donated.
    carry: the first carry; it is consumed (donated).
    reps: timed calls.
    profile_dir: if set, two more calls after the timed ones run inside a
      `jax.profiler.trace` written there.
    label: the name of a call in the profile and of the named scope around `fn`.
    lock_path: if set, the warm-up, timed and profiled calls run holding `exclusive(lock_path)`.

  Returns:
    The timing and the last carry.
  """
  jitted = jax.jit(named(label, fn), donate_argnums=0)
  carry = own_buffers(carry)
  compiled, compile_s = _compile(jitted, carry)
  memory, recompiled = memory_stats(compiled), False
  with exclusive(lock_path), warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Some donated buffers were not usable")
    for _ in range(2):
      try:
        carry = _call(compiled, carry)
      except (TypeError, ValueError):  # the output carry's types or shardings differ
        compiled, extra_s = _compile(jitted, carry)
        compile_s, recompiled = compile_s + extra_s, True
        carry = _call(compiled, carry)
    times = []
    for _ in range(reps):
      t = time.perf_counter()
      carry = _call(compiled, carry)
      times.append(time.perf_counter() - t)
    if profile_dir is not None:
      with jax.profiler.trace(profile_dir, create_perfetto_trace=True):
        for i in range(_PROFILED_CALLS):
          with jax.profiler.StepTraceAnnotation(label, step_num=i):
            carry = _call(compiled, carry)
      _write_scope_times(profile_dir, compiled, float(np.median(times)))
  return Timing(compile_s=compile_s, times_s=tuple(times), memory=memory,
                recompiled=recompiled), carry


_PROFILED_CALLS = 2


def _write_scope_times(profile_dir: str, compiled: jax.stages.Compiled,
                       wall_s: float) -> None:
  """Writes the profiled calls' device time by our named scopes to `profile_dir`/scopes.json
  and .txt (see `hrljax.bench.profile`), with the share of the timed calls' median wall time
  `wall_s` that the attributed kernels cover, and logs the table."""
  times = profile.scope_times(profile_dir, compiled.as_text(), _PROFILED_CALLS)
  covered = sum(times.values()) / wall_s
  with open(os.path.join(profile_dir, "scopes.json"), "w") as f:
    json.dump({"seconds_per_call": times, "wall_s_per_call": wall_s, "coverage": covered}, f,
              indent=2)
  table = (profile.format_times(times) + f"\nattributed {covered:.0%} of the "
           f"{wall_s * 1e3:.1f} ms wall time per timed call")
  if jax.default_backend() == "cpu":
    table += " (CPU: ops overlap on threads and tracing slows them, so this can exceed 100%)"
  elif "--xla_gpu_enable_command_buffer=" in os.environ.get("XLA_FLAGS", "").split():
    table += ("\n(command buffers off: every kernel is launched alone, so the rest of the wall "
              "time is most likely the GPU waiting between launches; the shares are of kernel time)")
  elif covered < 0.5:
    table += ("\n(on a GPU, kernels run inside XLA command buffers may carry no HLO op "
              "(openxla/xprof#3070): profile in a process started with "
              "XLA_FLAGS=--xla_gpu_enable_command_buffer= to attribute them)")
  with open(os.path.join(profile_dir, "scopes.txt"), "w") as f:
    f.write(table + "\n")
  print(f"device time by scope ({profile_dir}):\n{table}", file=sys.stderr, flush=True)


def _call(compiled: jax.stages.Compiled, carry: Any) -> Any:
  """One call, waited for; returns the next carry."""
  carry, aux = compiled(carry)
  jax.block_until_ready((carry, aux))
  return carry
