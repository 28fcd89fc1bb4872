"""The command line (bad input, a failing part, one real part end to end), the floor reference
model, and `measure`: chaining, donation, profiles and named scopes."""

import fcntl
import glob
import json
import types

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from hrljax.bench.cli import _run_part, main
from hrljax.bench.config import BenchConfig
from hrljax.bench.floor import build_floor
from hrljax.bench.timing import exclusive, measure, named
from hrljax.envs import make_config
from hrljax.envs.model import build_model
from hrljax.envs.walkers import get_walker


def test_unknown_body_is_one_line_exit_2(capsys):
  assert main(["--body", "octopus"]) == 2
  err = capsys.readouterr().err
  assert err.startswith("error: unknown body 'octopus'; valid bodies: ball,")
  assert err.count("\n") == 1 and "Traceback" not in err


def test_indivisible_minibatches_is_one_line_exit_2(capsys):
  assert main(["--num-envs", "12"]) == 2
  assert capsys.readouterr().err.startswith("error: (d) splits the envs into ll.num_minibatches=8")


def test_defaults_by_backend():
  cpu, gpu = BenchConfig().resolved("cpu"), BenchConfig().resolved("gpu")
  assert (cpu.num_envs, cpu.arena) == ((64,), "short")
  assert (gpu.num_envs, gpu.arena) == ((1024, 4096), "full")
  assert BenchConfig(num_envs=(8,)).resolved("gpu").num_envs == (8,)
  assert BenchConfig(parts=("d", "a", "floor")).ordered_parts == ("floor", "a", "d")


@pytest.mark.parametrize("body", ["ball", "ant"])
def test_floor_has_the_corridors_walker_and_solver(body):
  cfg = make_config("short")
  walker = get_walker(body)
  floor, corridor = build_floor(cfg, walker), build_model(cfg, walker)
  for field in ("timestep", "iterations", "ls_iterations", "solver", "disableflags", "cone",
                "integrator"):
    assert getattr(floor.opt, field) == getattr(corridor.opt, field), field
  assert (floor.nq, floor.nv, floor.nu, floor.nsensordata) == (
      corridor.nq, corridor.nv, corridor.nu, corridor.nsensordata)
  torso = lambda m: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
  walker_geoms = lambda m: [g for g in range(m.ngeom) if m.geom_bodyid[g] >= torso(m)]
  for name in ("geom_friction", "geom_solref", "geom_condim", "geom_size", "geom_contype"):
    np.testing.assert_array_equal(getattr(floor, name)[walker_geoms(floor)],
                                  getattr(corridor, name)[walker_geoms(corridor)], name)
  np.testing.assert_allclose(floor.body_mass[1:], corridor.body_mass[-(floor.nbody - 1):])
  # No walls: only the floor plane outside the walker.
  assert floor.ngeom - len(walker_geoms(floor)) == 1


def test_measure_chains_calls_and_recompiles_a_drifting_carry():
  # The first carry is int32; the output is float32, so the warm-up compiles once more.
  timing, carry = measure(lambda c: (c.astype(jnp.float32) + 1, ()), jnp.zeros(3, jnp.int32),
                          reps=4)
  np.testing.assert_array_equal(carry, np.full(3, 2 + 4))  # two warm-ups and four timed calls
  assert timing.recompiled and len(timing.times_s) == 4
  timing, carry = measure(lambda c: (c + 1, c.sum()), jnp.zeros(3), reps=2)
  assert not timing.recompiled and float(carry[0]) == 4.0


def test_measure_donates_a_carry_that_shares_buffers():
  # One buffer in two leaves (as `init` may build): XLA refuses to donate it twice unless
  # `measure` gives every leaf a buffer of its own first.
  x = jnp.zeros(3)
  timing, carry = measure(lambda c: ({"a": c["a"] + 1, "b": c["b"] + 2}, ()), {"a": x, "b": x},
                          reps=1)
  np.testing.assert_array_equal(carry["a"], np.full(3, 3.0))
  np.testing.assert_array_equal(carry["b"], np.full(3, 6.0))
  assert not x.is_deleted()  # the caller's array was copied, not donated


def test_measure_writes_a_profile_with_named_scopes(tmp_path):
  timing, _ = measure(lambda c: (jnp.sin(c), ()), jnp.zeros(3), reps=1,
                      profile_dir=str(tmp_path), label="toy_call")
  assert len(timing.times_s) == 1
  assert glob.glob(str(tmp_path / "plugins" / "profile" / "*" / "*.xplane.pb"))
  text = jax.jit(named("walls_physics", jnp.sin)).lower(jnp.zeros(3)).as_text(debug_info=True)
  assert "walls_physics" in text


def test_a_failing_part_is_a_skipped_result():
  def run(part, num_envs):
    raise RuntimeError("RESOURCE_EXHAUSTED: out of memory\nmore detail")

  r = _run_part(types.SimpleNamespace(run=run, substeps=5), "c", 16384)
  assert (r.part, r.num_envs, r.timing) == ("c", 16384, None)
  assert r.skipped == "failed: RuntimeError: RESOURCE_EXHAUSTED: out of memory"


def test_floor_part_end_to_end(tmp_path, capsys):
  out = str(tmp_path / "bench")
  assert main(["--parts", "floor", "--num-envs", "2", "--steps", "2", "--reps", "2",
               "--out", out]) == 0
  data = json.load(open(out + ".json"))
  (r,) = data["results"]
  assert (r["part"], r["num_envs"], r["env_steps_per_call"], r["n_substeps"]) == ("floor", 2, 4, 5)
  assert len(r["times_s"]) == 2 and r["env_steps_per_s"] > 0 and r["compile_s"] > 0
  assert r["physics_steps_per_s"] == pytest.approx(5 * r["env_steps_per_s"])
  assert r["memory_bytes"]["total"] > 0 and data["ratios"] == []
  assert "| 2 | bare walker, flat floor (physics) |" in capsys.readouterr().out


def _locked_elsewhere(path) -> bool:
  with open(path, "a") as f:
    try:
      fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      return True
    fcntl.flock(f, fcntl.LOCK_UN)
    return False


def test_exclusive_holds_the_lock_for_the_block(tmp_path):
  path = str(tmp_path / "timing.lock")
  with exclusive(path):
    assert _locked_elsewhere(path)
  assert not _locked_elsewhere(path)
  with exclusive(None):  # no lock asked for
    pass
