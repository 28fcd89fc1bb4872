"""`EnvConfig.physics='warp'`: the env on MJX's Warp implementation against MJX-JAX, from the
same starts under the same actions (8 envs, `jit`, `vmap`, `lax.scan` of `env.step`).

The tolerances were measured on a CPU (docs/warp.md): the Ball (no joint limits, one contact
with the floor) stays within 1e-4 of MJX-JAX over 20 steps at the default solver settings. The
Ant at those settings (one Newton iteration) departs by over a metre in 20 steps of random
actions once its joint limits and feet engage: the two stop short of the constraint solution
in different places. With the solver run to convergence (20 Newton and 20 line-search
iterations) it stays within 1e-2, so the gap is the unconverged solver, not the model.
"""

from __future__ import annotations

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.bench.cli import main as bench_main
from hrljax.envs import make_config
from hrljax.envs.corridor import CorridorEnv
from hrljax.envs.walkers import get_walker

pytest.importorskip("warp", reason="warp-lang is not installed (pip install -e '.[warp]')")

ENVS, STEPS = 8, 20


CONVERGED = 20
"""Newton and line-search iterations at which the Ant's two solvers agree."""


@functools.cache
def _env(name: str, physics: str, iterations: int | None = None) -> CorridorEnv:
  solver = {} if iterations is None else dict(solver_iterations=iterations,
                                              ls_iterations=iterations)
  return CorridorEnv(make_config("short", physics=physics, **solver), get_walker(name),
                     batch_size=ENVS)


@functools.cache
def _trajectory(name: str, physics: str, iterations: int | None = None):
  """(qpos, qvel, rays) of every step, each (STEPS, ENVS, ...), from the starts of keys 0 under
  random actions."""
  env = _env(name, physics, iterations)
  actions = jax.random.uniform(jax.random.PRNGKey(1), (STEPS, ENVS, env.action_size),
                               minval=-1.0, maxval=1.0)

  @jax.jit
  def run(keys, actions):
    step = jax.vmap(env.step)
    states = jax.lax.scan(lambda s, a: (step(s, a),) * 2, jax.vmap(env.reset)(keys), actions)[1]
    return states.data.qpos, states.data.qvel, states.obs.rays

  return jax.tree.map(np.asarray, run(jax.random.split(jax.random.PRNGKey(0), ENVS), actions))


def _gaps(name: str, iterations: int | None = None) -> tuple[np.ndarray, ...]:
  """Per step, the largest |jax - warp| of qpos, qvel and rays."""
  a, b = _trajectory(name, "jax", iterations), _trajectory(name, "warp", iterations)
  return tuple(np.abs(x - y).reshape(STEPS, -1).max(axis=1) for x, y in zip(a, b))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ball", "damaged-ball"])
def test_ball_on_warp_follows_mjx_jax(name):
  """20 steps of random actions: qpos within 1e-5, qvel within 2e-4, rays within 5e-4
  (measured on a CPU: 2.4e-6, 3.6e-5, 5.2e-5)."""
  qpos, qvel, rays = _gaps(name)
  assert qpos.max() < 1e-5 and qvel.max() < 2e-4 and rays.max() < 5e-4, (qpos, qvel, rays)


def test_warp_warns_of_overflows_but_not_of_the_solvers_iteration_limits():
  """Warp's per-step prints that the solver (1 Newton iteration) and its line search (4) used
  every iteration they have are off, in both models a substep uses; its overflow warnings
  (contacts past the pool, say) stay on."""
  from mujoco.mjx.third_party.mujoco_warp import OverflowType  # pylint: disable=g-import-not-at-top
  env = _env("ant", "warp")
  for model in (env.substeps.model, env.substeps.quiet):
    flags = OverflowType(int(model.opt._impl.warn_overflow))  # pylint: disable=protected-access
    assert not flags & (OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS), flags
    assert flags & OverflowType.BROADPHASE and flags & OverflowType.NARROWPHASE, flags


@pytest.mark.slow
def test_damaged_ball_on_warp_has_inverted_gears():
  """The Warp model carries the damaged ball's inverted gears, and the same actions drive the
  two balls apart."""
  ball, damaged = (_env(n, "warp").mjx_model for n in ("ball", "damaged-ball"))
  np.testing.assert_array_equal(np.asarray(damaged.actuator_gear), -np.asarray(ball.actuator_gear))
  assert np.abs(_trajectory("ball", "warp")[0] - _trajectory("damaged-ball", "warp")[0]).max() > 0.1


@pytest.mark.slow
def test_ant_on_warp_follows_mjx_jax_with_a_converged_solver():
  """20 steps of random actions at 20 Newton and line-search iterations: qpos within 1e-3,
  qvel within 2e-2, rays within 5e-2 (measured on a CPU: 2.4e-4, 5.6e-3, 7.4e-3)."""
  qpos, qvel, rays = _gaps("ant", CONVERGED)
  assert qpos.max() < 1e-3 and qvel.max() < 2e-2 and rays.max() < 5e-2, (qpos, qvel, rays)


@pytest.mark.slow
@pytest.mark.parametrize("body", ["ball", "ant"])
def test_the_bench_steps_every_physics_part_on_warp(body, tmp_path):
  """`make bench ARGS="--physics warp"`: floor, (a) and (b) run (the floor's start batched by a
  vmap, which leaves Warp's shared fields unbatched), none skipped."""
  out = str(tmp_path / "bench")
  assert bench_main(["--body", body, "--physics", "warp", "--parts", "floor", "a", "b",
                     "--num-envs", "4", "--steps", "2", "--reps", "1", "--out", out]) == 0
  data = json.load(open(out + ".json"))
  assert [r["part"] for r in data["results"]] == ["floor", "a", "b"]
  assert all(r["env_steps_per_s"] > 0 for r in data["results"]), data["results"]
  assert data["meta"]["config"]["bench"]["physics"] == "warp"
