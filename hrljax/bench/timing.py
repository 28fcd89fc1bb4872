"""Compiling and timing one jitted function whose output carry feeds its next call.

The method: strip weak types from the first carry, compile ahead of time (the compile time is
measured alone and the compiled executable gives its memory analysis), call it twice to warm up,
then time `reps` calls, each ended by `block_until_ready`; the median is reported. Calls go to
the compiled executable itself, so a carry whose types drift can never silently recompile inside
the timed calls: it would raise, and `measure` compiles once more during the warm-up instead.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np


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


def strip_weak_type(tree: Any) -> Any:
  """`tree` with every leaf a strongly typed array of the same dtype (as Brax does)."""
  return jax.tree.map(lambda x: jnp.asarray(x).astype(jnp.asarray(x).dtype), tree)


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


def measure(fn: Callable[[Any], tuple[Any, Any]], carry: Any, reps: int,
            profile_dir: str | None = None, label: str = "call") -> tuple[Timing, Any]:
  """Compiles `fn`, warms it up twice, then times `reps` chained calls.

  Args:
    fn: `carry -> (carry, aux)`, jitted here with the carry donated.
    carry: the first carry; it is consumed (donated).
    reps: timed calls.
    profile_dir: if set, two more calls after the timed ones run inside a
      `jax.profiler.trace` written there.
    label: the name of a call in the profile.

  Returns:
    The timing and the last carry.
  """
  jitted = jax.jit(fn, donate_argnums=0)
  carry = strip_weak_type(carry)
  compiled, compile_s = _compile(jitted, carry)
  memory, recompiled = memory_stats(compiled), False
  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="Some donated buffers were not usable")
    for _ in range(2):
      try:
        carry, aux = compiled(carry)
      except TypeError:  # the output carry's types differ from the first carry's
        compiled, extra_s = _compile(jitted, carry)
        compile_s, recompiled = compile_s + extra_s, True
        carry, aux = compiled(carry)
      jax.block_until_ready((carry, aux))
    times = []
    for _ in range(reps):
      t = time.perf_counter()
      carry, aux = compiled(carry)
      jax.block_until_ready((carry, aux))
      times.append(time.perf_counter() - t)
    if profile_dir is not None:
      with jax.profiler.trace(profile_dir):
        for i in range(2):
          with jax.profiler.StepTraceAnnotation(label, step_num=i):
            carry, aux = compiled(carry)
            jax.block_until_ready((carry, aux))
  return Timing(compile_s=compile_s, times_s=tuple(times), memory=memory,
                recompiled=recompiled), carry
