"""`Substeps`: the sensors skipped in the first n - 1 physics steps change no result."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from hrljax.envs import make_config, make_env
from hrljax.envs.substeps import Substeps, without_sensors

from .rollouts import compile_jit, to_numpy


def test_without_sensors_copies_the_model(bodies):
  m = bodies.jitted("ant").env.mj_model
  quiet = without_sensors(m)
  assert quiet.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_SENSOR
  assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_SENSOR


def test_first_substeps_skip_the_sensors(bodies):
  substeps = Substeps(bodies.jitted("ant").env.mj_model, 5)
  assert substeps.quiet.opt.disableflags & mjx.DisableBit.SENSOR
  assert not substeps.model.opt.disableflags & mjx.DisableBit.SENSOR
  with pytest.raises(ValueError, match="at least one physics step"):
    Substeps(bodies.jitted("ant").env.mj_model, 0)


def test_corridor_physics_equals_plain_steps(bodies):
  """From a mid-rollout Ant state (feet on the floor, the accelerometer reading contact
  forces), `physics_step` equals `n_substeps` plain `mjx.step`s on every `mjx.Data` field, and
  the quiet substeps really skip the sensors (they leave `sensordata` as it was)."""
  env = bodies.jitted("ant").env
  rollout, t = bodies.rollout("ant"), 60
  state, action = rollout.at(t), rollout.actions[t]
  m, quiet = env.mjx_model, mjx.put_model(without_sensors(env.mj_model), impl="jax")

  def both(state, action):
    data, layout = state.data, state.info.layout
    fast = env.physics_step(data, action, layout)
    d = data.replace(ctrl=fast.ctrl, mocap_pos=fast.mocap_pos)
    plain = jax.lax.fori_loop(0, env.cfg.n_substeps, lambda _, d: mjx.step(m, d), d)
    return fast, plain, mjx.step(quiet, data.replace(ctrl=fast.ctrl)).sensordata

  fast, plain, quiet_sensors = to_numpy(compile_jit(jax.vmap(both), state, action)(state, action))
  assert np.abs(fast.sensordata).max() > 0.0
  np.testing.assert_array_equal(quiet_sensors, np.asarray(state.data.sensordata))
  leaves_fast = jax.tree_util.tree_leaves_with_path(fast)
  leaves_plain = jax.tree.leaves(plain)
  for (path, a), b in zip(leaves_fast, leaves_plain):
    np.testing.assert_array_equal(a, b, err_msg=jax.tree_util.keystr(path))


def test_one_substep_is_one_step_without_a_loop():
  """n = 1 traces exactly `mjx.step` of the sensing model, without the substep loop (of zero
  trips) that n = 3 adds around its first two steps: the tiny configs of `tests/run` take one
  physics step per env step, and XLA compiles one `mjx.step`, not two."""
  env = make_env("ball", config=make_config("short", timestep=0.05))
  substeps = Substeps(env.mj_model, 1)
  d = substeps.make_data()
  ours = jax.make_jaxpr(substeps)(d)
  assert str(ours) == str(jax.make_jaxpr(lambda d: mjx.step(substeps.model, d))(d))
  loops = lambda jaxpr: sum(e.primitive.name in ("scan", "while") for e in jaxpr.eqns)
  assert loops(jax.make_jaxpr(Substeps(env.mj_model, 3))(d).jaxpr) == loops(ours.jaxpr) + 1
