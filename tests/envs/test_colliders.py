"""The corridor's collision proxy against C MuJoCo with every wall colliding."""

from __future__ import annotations

import copy

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from hrljax.envs import arena
from hrljax.envs.walkers import WALL_BIT

from .rollouts import _compile, to_numpy

STEPS = 40
"""Env steps (2 s) of each trajectory: enough for the ball to reach the wall and stop."""
SPEED = 8.0
"""Initial speed (m/s) of the ball's x slide, towards its layout's first wall."""


def _geom(m: mujoco.MjModel, name: str) -> int:
  return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)


def _c_trajectory(m: mujoco.MjModel, data, n_substeps: int) -> tuple[np.ndarray, set[str]]:
  """(STEPS, nq) qpos after each env step of C `mj_step` (float64) from the numpy mjx.Data
  `data` with zero controls, and the names of the geoms the walker touched."""
  d = mujoco.MjData(m)
  d.qpos[:], d.qvel[:] = data.qpos, data.qvel
  d.mocap_pos[:], d.mocap_quat[:] = data.mocap_pos, data.mocap_quat
  mujoco.mj_forward(m, d)
  qpos, touched = [], set()
  for _ in range(STEPS):
    for _ in range(n_substeps):
      mujoco.mj_step(m, d)
      for c in d.contact[:d.ncon]:
        touched.update(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in c.geom)
    qpos.append(d.qpos.copy())
  return np.stack(qpos), touched


def test_wall_proxy_collides_like_every_wall(bodies):
  """A ball sent at 8 m/s into its layout's first wall follows, under MJX with the one proxy
  box, the trajectory that C MuJoCo computes on the same model with all 8 wall boxes colliding
  and the proxy switched off; with no wall colliding it would have gone through."""
  env = bodies.jitted("ball").env
  state = jax.tree.map(lambda x: x[0], bodies.rollout("ball").at(0))
  qvel = state.data.qvel.copy()
  qvel[0] = SPEED
  np_data = state.data.replace(qvel=qvel)
  data = jax.tree.map(jnp.asarray, np_data)
  layout = state.info.layout

  def trajectory(data):
    def body(d, _):
      d = env.physics_step(d, jnp.zeros(env.action_size), layout)
      return d, d.qpos
    return jax.lax.scan(body, data, length=STEPS)[1]

  ours = np.asarray(_compile(trajectory, data)(data))

  walls = [_geom(env.mj_model, f"wall_{i}") for i in range(env.cfg.arena.n_walls)]
  every_wall = copy.deepcopy(env.mj_model)
  every_wall.geom_conaffinity[walls] = WALL_BIT
  every_wall.body_conaffinity[env.mj_model.geom_bodyid[walls]] = WALL_BIT
  every_wall.geom_conaffinity[_geom(env.mj_model, "wall_proxy")] = 0
  no_wall = copy.deepcopy(every_wall)
  no_wall.geom_conaffinity[walls] = 0
  ref, touched = _c_trajectory(every_wall, np_data, env.cfg.n_substeps)
  free, _ = _c_trajectory(no_wall, np_data, env.cfg.n_substeps)

  centres = to_numpy(jax.vmap(lambda l: arena.wall_centres(l, env.cfg.arena))(env.pool))
  wall_face = centres[int(layout), :, 0].min() - env.cfg.arena.wall_thickness / 2
  assert any(name.startswith("wall_") for name in touched if name)
  assert ref[:, 0].max() < wall_face and free[:, 0].max() > wall_face + 1.0
  np.testing.assert_allclose(ours[:, :2], ref[:, :2], atol=2e-3)
