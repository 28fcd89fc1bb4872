"""The command line's handling of bad input, the floor reference model and `measure`'s chaining
(none of these compile an env)."""

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from hrljax.bench.cli import main
from hrljax.bench.config import BenchConfig
from hrljax.bench.floor import build_floor
from hrljax.bench.timing import measure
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
