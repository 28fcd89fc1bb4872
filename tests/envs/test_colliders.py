"""The corridor's collisions against C MuJoCo with every wall colliding.

The env collides the walker with one wall proxy box that it moves onto the nearest jutting wall
each control step, and with four static planes bounding the corridor (`hrljax.envs.model`).
The reference is the same corridor in C MuJoCo (float64 `mj_step`) where all 8 wall boxes
collide and the proxy is switched off; without any wall or bound the ball would go through.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from hrljax.envs import arena
from hrljax.envs.model import build_xml
from hrljax.envs.walkers import WALL_BIT

from .rollouts import compile_jit, to_numpy

STEPS = 40
"""Env steps (2 s) of each trajectory: enough for the ball to reach a wall and stop."""
SPEED = 8.0
"""Initial speed (m/s) of the ball's x or y slide."""
KICKS = {"first wall": (0, SPEED), "back end": (0, -SPEED), "left side": (1, SPEED),
         "right side": (1, -SPEED)}
"""(slide dof, velocity) that sends the ball at each obstacle from its start near (0, 0); for
a side wall its head is turned to face along y first (the ball rolls only along its heading
and stops within centimetres when pushed sideways)."""
BOUNDS = ("bound_left", "bound_right", "bound_back", "bound_front")
"""The corridor's bounding planes."""
YAW_DOF = 3
"""qpos/qvel index of the ball's steer hinge (after the x, y, z slides)."""


def _reference(env, colliders: bool) -> mujoco.MjModel:
  """The env's corridor with the wall proxy off and, if `colliders`, all 8 walls colliding;
  if not, the bounding planes off too."""
  spec = mujoco.MjSpec.from_string(build_xml(env.cfg, env.walker))
  spec.geom("wall_proxy").conaffinity = 0
  for i in range(env.cfg.arena.n_walls):
    spec.geom(f"wall_{i}").conaffinity = WALL_BIT if colliders else 0
  if not colliders:
    for name in BOUNDS:
      spec.geom(name).conaffinity = 0
  return spec.compile()


def _c_trajectory(m: mujoco.MjModel, data, n_substeps: int) -> tuple[np.ndarray, int]:
  """(STEPS, nq) qpos after each env step of C `mj_step` from one env's numpy mjx.Data `data`
  with zero controls, and the number of substeps with a contact other than the floor's."""
  d = mujoco.MjData(m)
  d.qpos[:], d.qvel[:] = data.qpos, data.qvel
  d.mocap_pos[:], d.mocap_quat[:] = data.mocap_pos, data.mocap_quat
  floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
  qpos, touching = [], 0
  for _ in range(STEPS):
    for _ in range(n_substeps):
      mujoco.mj_step(m, d)
      touching += any(floor not in c.geom for c in d.contact[:d.ncon])
    qpos.append(d.qpos.copy())
  return np.stack(qpos), touching


@pytest.fixture(scope="module")
def kicked(bodies):
  """The ball's env, its start state (env 0 of the rollout), the C reference models with and
  without colliding walls and bounds, and, per kick, the start data (numpy) and the MJX
  trajectory (STEPS, nq)."""
  env = bodies.jitted("ball").env
  state = jax.tree.map(lambda x: x[0], bodies.rollout("ball").at(0))
  starts = {}
  for name, (dof, v) in KICKS.items():
    qpos, qvel = state.data.qpos.copy(), state.data.qvel.copy()
    qvel[dof] = v
    if dof == 1:
      qpos[YAW_DOF] = np.pi / 2
    starts[name] = state.data.replace(qpos=qpos, qvel=qvel)
  batch = jax.tree.map(lambda *x: jnp.asarray(np.stack(x)), *starts.values())

  def trajectory(data):
    def body(d, _):
      d = env.physics_step(d, jnp.zeros(env.action_size), state.info.layout)
      return d, d.qpos
    return jax.lax.scan(body, data, length=STEPS)[1]

  ours = to_numpy(compile_jit(jax.vmap(trajectory), batch)(batch))
  references = _reference(env, True), _reference(env, False)
  return env, state, references, {name: (starts[name], ours[i]) for i, name in enumerate(KICKS)}


@pytest.mark.parametrize("kick", list(KICKS))
def test_collisions_match_c_mujoco_with_every_wall(kicked, kick):
  """Sent at 8 m/s at the first wall (met by the proxy), the back wall or a side wall (the
  bounding planes), the ball follows under MJX the C reference's trajectory; the reference
  touches the obstacle, and with no wall or bound colliding the ball would have gone more than
  a metre past it."""
  env, state, (walled, open_), runs = kicked
  start, ours = runs[kick]
  dof, v = KICKS[kick]
  ref, touching = _c_trajectory(walled, start, env.cfg.n_substeps)
  free, _ = _c_trajectory(open_, start, env.cfg.n_substeps)
  a = env.cfg.arena
  if kick == "first wall":
    layout = jax.tree.map(lambda x: x[int(state.info.layout)], env.pool)
    face = float(arena.wall_centres(layout, a)[:, 0].min()) - a.wall_thickness / 2
  else:
    face = {"back end": a.back_wall_x, "left side": a.width / 2, "right side": -a.width / 2}[kick]
  sign = np.sign(v)
  assert touching > 0
  assert (sign * (ref[:, dof] - face)).max() < 0.0
  assert (sign * (free[:, dof] - face)).max() > 1.0
  np.testing.assert_allclose(ours[:, :2], ref[:, :2], atol=2e-3)
