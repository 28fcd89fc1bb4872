"""Device time by named scope from a real profiler trace and the compiled HLO."""

import gzip
import json

import jax
import jax.numpy as jnp
import pytest

from hrljax.bench import profile
from hrljax.bench.timing import measure

_HLO = """HloModule jit_update, entry_computation_layout={()->f32[]}

%body (p: f32[]) -> f32[] {
  %p = f32[] parameter(0)
  ROOT %fusion.3 = f32[] fusion(%p), kind=kLoop, calls=%fc, metadata={op_name="jit(update)/rollout/while/body/env_step/vmap(rays)/reduce_min" source_file="x.py"}
}

ENTRY %main () -> f32[] {
  %while.1 = f32[] while(%c), condition=%cond, body=%body, metadata={op_name="jit(update)/rollout/while"}
  %dot.2 = f32[8,8]{1,0} dot(%a, %b), lhs_contracting_dims={1}, metadata={op_name="jit(update)/transpose(jvp(ll_ppo))/dot_general"}
  ROOT copy.4 = f32[] copy(%while.1), metadata={op_name="jit(update)/copy"}
}
"""


def test_op_scopes_reads_the_chain_of_our_scopes_through_transformations():
  scopes, containers = profile.op_scopes(_HLO)
  assert scopes == {"fusion.3": "rollout/env_step/rays", "while.1": "rollout",
                    "dot.2": "ll_ppo", "copy.4": ""}
  assert containers == {"while.1"}


def _profiled(tmp_path, n_big: int, n_small: int):
  """A function whose `ll_ppo` scope does `n_big` matmuls and `rollout/rays` `n_small`."""
  def f(x):
    with jax.named_scope("rollout"):
      y = jax.vmap(lambda r: jax.named_scope("rays")(lambda: jnp.tanh(r @ x))())(x)
      for _ in range(n_small - 1):
        y = jnp.tanh(y @ x)
    with jax.named_scope("ll_ppo"):
      for _ in range(n_big):
        y = jnp.tanh(y @ x)
    return y
  x = jnp.full((384, 384), 1e-3)
  compiled = jax.jit(f).lower(x).compile()
  compiled(x).block_until_ready()
  with jax.profiler.trace(str(tmp_path), create_perfetto_trace=True):
    for _ in range(3):
      compiled(x).block_until_ready()
  return profile.scope_times(str(tmp_path), compiled.as_text(), calls=3)


def _write_trace(trace_dir, events):
  run = trace_dir / "plugins" / "profile" / "run"
  run.mkdir(parents=True)
  with gzip.open(run / "perfetto_trace.json.gz", "wt") as f:
    json.dump({"traceEvents": events}, f)


def _kernel(op, dur_us, pid=1, module="jit_update"):
  return {"ph": "X", "pid": pid, "dur": dur_us, "args": {"hlo_op": op, "hlo_module": module}}


def test_scope_times_sums_device_kernels_by_scope_per_call(tmp_path):
  gpu = {"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}}
  host = {"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/host:CPU"}}
  _write_trace(tmp_path, [
      gpu, host,
      _kernel("fusion.3", 300), _kernel("fusion.3", 100),   # rays, twice
      _kernel("dot.2", 600),                                 # ll_ppo
      _kernel("copy.4", 20),                                 # outside our scopes
      _kernel("while.1", 5000),                              # container: its body counts
      _kernel("dot.2", 7000, pid=2),                         # host event of the same op
      _kernel("dot.2", 9000, module="jit_other"),            # another executable
      _kernel("unknown.9", 4000),                            # not in this HLO
      {"ph": "i", "pid": 1, "args": {"hlo_op": "dot.2"}},    # not a duration event
  ])
  times = profile.scope_times(str(tmp_path), _HLO, calls=2)
  assert times == pytest.approx({"ll_ppo": 300e-6, "rollout/env_step/rays": 200e-6,
                                 "(outside our scopes)": 10e-6})
  assert list(times) == ["ll_ppo", "rollout/env_step/rays", "(outside our scopes)"]


def test_scope_times_splits_a_real_trace_by_scope(tmp_path):
  times = _profiled(tmp_path, n_big=40, n_small=1)
  assert set(times) <= {"ll_ppo", "rollout/rays", "rollout", "(outside our scopes)"}
  assert times["ll_ppo"] > 0 and times["rollout/rays"] > 0
  assert list(times)[0] == "ll_ppo"
  table = profile.format_times(times)
  assert table.splitlines()[1].startswith("ll_ppo") and "total" in table.splitlines()[-1]


def test_scope_times_needs_a_perfetto_trace(tmp_path):
  with pytest.raises(FileNotFoundError, match="perfetto_trace"):
    profile.scope_times(str(tmp_path), _HLO, calls=1)


def test_measure_with_a_profile_writes_the_scope_table(tmp_path):
  def step(x):
    with jax.named_scope("ll_ppo"):
      return jnp.tanh(x @ x), None

  timing, _ = measure(step, jnp.full((256, 256), 1e-3), reps=2, profile_dir=str(tmp_path))
  saved = json.loads((tmp_path / "scopes.json").read_text())
  assert saved["seconds_per_call"]["ll_ppo"] > 0
  assert saved["wall_s_per_call"] == pytest.approx(timing.median_s)
  assert saved["coverage"] == pytest.approx(sum(saved["seconds_per_call"].values())
                                            / timing.median_s)
  assert "attributed" in (tmp_path / "scopes.txt").read_text()
