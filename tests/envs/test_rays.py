"""Rays: the caster on hand-computed cases, on rotated geoms against C MuJoCo and against
`mjx.ray`, the casts in `state.obs.rays` against C MuJoCo's `mj_ray`, and the fan's geometry."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from hrljax.envs import BODIES, rays
from .rollouts import N_ENVS, N_STEPS

TOL = 1e-4
"""Largest allowed difference between an MJX and a C MuJoCo ray reading, metres."""
PROBE = 1e-6
"""Shift (metres) and tilt (radians) of the probes that tell a grazing ray."""
TIMES = (0, 10, 50, 120, N_STEPS)
"""Rollout steps whose states are compared (0 is the reset state)."""
MJX_TOL = 1e-5
"""Largest allowed difference between our caster's and `mjx.ray`'s readings, metres."""
TINY_XML = """
<mujoco>
  <asset><material name="clear" rgba="1 1 1 0"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <geom name="box" type="box" pos="3 0 1" size="0.5 1 1"/>
    <geom name="hidden" type="sphere" pos="1 0 1" size="0.1" rgba="0 0 0 0"/>
    <geom name="glass" type="box" pos="1.5 0 1" size="0.1 0.1 0.1" material="clear"/>
    <geom name="other_group" type="capsule" pos="2 0 1" size="0.1 0.1" group="2"/>
    <site name="ahead" pos="0 0 1" zaxis="1 0 0"/>
    <site name="up" pos="0 0 1" zaxis="0 0 1"/>
    <site name="slant_down" pos="0 0 1" zaxis="0 -0.6 -0.8"/>
  </worldbody>
</mujoco>"""
"""A floor (10 m x 10 m, top at z = 0) and a box over x in [2.5, 3.5], y in [-1, 1], z in [0, 2],
seen by the rays; on the way from the origin to the box an invisible sphere, a box of invisible
material and a capsule of group 2, none of them seen; three sites at (0, 0, 1)."""
GROUP_0 = (1, 0, 0, 0, 0, 0)
"""Geom-group mask of the tiny model's rays."""


def c_reading(m: mujoco.MjModel, d: mujoco.MjData, pnt: np.ndarray, vec: np.ndarray,
              geomgroup: np.ndarray, ray_max: float) -> float:
  """C MuJoCo's reading of one ray: `mj_ray` distance, a miss read as and clipped to `ray_max`."""
  geomid = np.zeros(1, np.int32)
  dist = mujoco.mj_ray(m, d, pnt, vec, geomgroup, 1, -1, geomid)
  return ray_max if dist < 0.0 else min(dist, ray_max)


def probes(pnt: np.ndarray, vec: np.ndarray, eps: float) -> list[tuple[np.ndarray, np.ndarray]]:
  """Rays near (pnt, vec): the origin shifted by +-eps along x, y, z, the unit direction tilted
  by +-eps radians about two axes normal to it; 10 (pnt, vec) pairs."""
  a = np.cross(vec, [0.0, 0.0, 1.0])
  a = a / np.linalg.norm(a) if np.linalg.norm(a) > 1e-6 else np.array([1.0, 0.0, 0.0])
  b = np.cross(vec, a)
  shifted = [(pnt + s * eps * e, vec) for e in np.eye(3) for s in (1.0, -1.0)]
  tilted = [(pnt, math.cos(eps) * vec + s * math.sin(eps) * n) for n in (a, b)
            for s in (1.0, -1.0)]
  return shifted + tilted


def is_grazing(m, d, pnt, vec, geomgroup, ray_max) -> bool:
  """Whether a ray's float64 reading moves by more than TOL / 2 under a PROBE-sized nudge:
  it skims a face or passes an edge, so float32 rounding alone can move it past TOL."""
  nominal = c_reading(m, d, pnt, vec, geomgroup, ray_max)
  return any(abs(c_reading(m, d, p, v, geomgroup, ray_max) - nominal) > TOL / 2
             for p, v in probes(pnt, vec, PROBE))


def forwarded_mj_data(env, state, i: int) -> mujoco.MjData:
  """An MjData of `env.mj_model` holding env i's qpos, qvel and mocap_pos of a batched numpy
  `state`, with `mj_forward` run in float64."""
  d = mujoco.MjData(env.mj_model)
  d.qpos[:] = state.data.qpos[i]
  d.qvel[:] = state.data.qvel[i]
  d.mocap_pos[:] = state.data.mocap_pos[i]
  mujoco.mj_forward(env.mj_model, d)
  return d


def site_ids(env) -> np.ndarray:
  """(n_rays,) ids of the sites ray_00, ray_01, ..."""
  return np.array([mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_SITE, f"ray_{k:02d}")
                   for k in range(env.cfg.n_rays)])


def tiny() -> tuple[mujoco.MjModel, mjx.Data]:
  """The tiny model and its MJX data after kinematics."""
  m = mujoco.MjModel.from_xml_string(TINY_XML)
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  return m, mjx.put_data(m, d, impl="jax")


def test_caster_keeps_the_seen_geoms_by_type():
  """Of the tiny model the caster keeps the floor as a plane and the box as a box; the unseen
  sphere and capsule, of types it does not support, raise nothing. No static geoms or an
  excluded world body leave nothing."""
  m, _ = tiny()
  geom = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
  caster = rays.make_caster(m, GROUP_0)
  np.testing.assert_array_equal(caster.planes.ids, [geom("floor")])
  np.testing.assert_array_equal(caster.boxes.ids, [geom("box")])
  np.testing.assert_allclose(caster.boxes.size, [[0.5, 1.0, 1.0]])
  assert rays.seen_geoms(m, GROUP_0, flg_static=False).size == 0
  assert rays.seen_geoms(m, GROUP_0, bodyexclude=0).size == 0


@pytest.mark.parametrize("jit", [False, True])
@pytest.mark.parametrize("pnt, vec, expected", [
    ((0, 0, 1), (1, 0, 0), 2.5),  # straight at the box's near face, past the unseen geoms
    ((3, 0, 1), (1, 0, 0), 0.5),  # from the box's centre to its +x face
    ((3, 0, 1), (0, 0.6, 0.8), 1.25),  # from inside, out through the top before the side
    ((0, 1.5, 1), (1, 0, 0), math.inf),  # parallel to the box's +y face, beside it
    ((0, 0, 1), (0, 0, 1), math.inf),  # away from the floor
    ((0, 0, 1), (0, 0, -1), 1.0),  # straight down onto the floor
    ((4, -4, 1), (0.6, 0, -0.8), 1.25),  # slanting down onto the floor at x = 4.75
    ((4.5, -4.5, 1), (0.6, 0, -0.8), math.inf),  # would meet the plane at x = 5.25, off the floor
    ((0, 0, -1), (0, 0, 1), math.inf),  # up at the floor's back face
])
def test_ray_distance_hand_computed(pnt, vec, expected, jit):
  """`ray_distance` on the tiny model: hits at hand-computed distances, misses read inf."""
  m, d = tiny()
  caster = rays.make_caster(m, GROUP_0)
  fn = lambda p, v: rays.ray_distance(caster, d, p, v)
  fn = jax.jit(fn) if jit else fn
  dist = fn(jnp.array(pnt, jnp.float32), jnp.array(vec, jnp.float32))
  np.testing.assert_allclose(dist, expected, rtol=1e-6)


@pytest.mark.parametrize("ray_max, expected", [(3.0, [2.5, 3.0, 1.25]), (2.0, [2.0, 2.0, 1.25])])
def test_cast_rays_reads_along_site_z_clipped_to_ray_max(ray_max, expected):
  """From sites ahead, up and slant_down, `cast_rays` reads the box, nothing and the floor; a
  miss and a hit beyond `ray_max` read `ray_max`."""
  m, d = tiny()
  sites = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n)
                    for n in ("ahead", "up", "slant_down")])
  dist = rays.cast_rays(rays.make_caster(m, GROUP_0), d, sites, ray_max)
  np.testing.assert_allclose(dist, expected, rtol=1e-6)


def test_caster_refuses_unsupported_seen_geom():
  """A visible sphere in the rays' group cannot be cast against: the error names it."""
  m = mujoco.MjModel.from_xml_string(
      '<mujoco><worldbody><geom name="floor" type="plane" size="1 1 0.1"/>'
      '<geom name="ball" type="sphere" size="0.1" pos="0 0 1"/></worldbody></mujoco>')
  with pytest.raises(ValueError, match="'ball' of type mjGEOM_SPHERE"):
    rays.make_caster(m, GROUP_0)


ROTATED_XML = """
<mujoco>
  <worldbody>
    <geom name="slope" type="plane" size="6 6 0.1" euler="8 -5 0"/>
    <geom name="box" type="box" pos="3 0.5 1.2" size="0.6 0.9 0.4" euler="20 10 35"/>
    <geom name="post" type="box" pos="-2 -1.5 0.8" size="0.2 0.3 0.8" euler="0 0 -60"/>
  </worldbody>
</mujoco>"""
"""A floor tilted about x and y, a box rotated about all three axes and a box yawed by -60
degrees: every geom the corridor's rays meet is axis-aligned, so only these tell a rotation
(or a transposed frame) from none."""


def test_rotated_geoms_read_as_c_mujoco():
  """From four origins, 150 rays each in seeded random directions tilted downwards:
  `ray_distance` on the rotated geoms equals `mj_ray` within TOL (a miss read as inf), grazing
  rays excused (at most 1 %), and each geom is the first hit of at least 10 rays."""
  m = mujoco.MjModel.from_xml_string(ROTATED_XML)
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  caster = rays.make_caster(m, GROUP_0)
  assert caster.planes.ids.size == 1 and caster.boxes.ids.size == 2
  rng = np.random.default_rng(0)
  origins = np.repeat([[0, 0, 1], [3, -1.5, 2.5], [-1, 1, 0.6], [1, 0.5, 1.5]], 150, axis=0)
  vecs = rng.normal(size=origins.shape)
  vecs[:, 2] = -0.5 * np.abs(vecs[:, 2])
  vecs /= np.linalg.norm(vecs, axis=1, keepdims=True)
  ours = jax.jit(jax.vmap(lambda p, v: rays.ray_distance(caster, mjx.put_data(m, d, impl="jax"),
                                                         p, v)))(
      jnp.asarray(origins, jnp.float32), jnp.asarray(vecs, jnp.float32))
  group = np.array(GROUP_0, np.uint8)
  theirs = np.array([c_reading(m, d, p, v, group, np.inf) for p, v in zip(origins, vecs)])
  ours = np.asarray(ours, np.float64)
  both_miss = np.isinf(theirs) & np.isinf(ours)
  gap = np.abs(np.where(both_miss, 0.0, ours) - np.where(both_miss, 0.0, theirs))
  off = ~(gap <= TOL)  # a miss against a hit is inf (off), never nan
  excused = [is_grazing(m, d, p, v, group, np.inf) for p, v in zip(origins[off], vecs[off])]
  assert all(excused) and off.sum() <= 0.01 * len(vecs)
  first = np.zeros(1, np.int32)
  hit = [(mujoco.mj_ray(m, d, p, v, group, 1, -1, first), int(first[0]))[1]
         for p, v in zip(origins, vecs)]
  assert all(hit.count(g) >= 10 for g in range(m.ngeom))


def mjx_readings(env, data: mjx.Data) -> jax.Array:
  """(n_rays,) readings of one env's rays by `mjx.ray` with the env's geom groups."""
  sites = site_ids(env)
  pnt, vec = data.site_xpos[sites], data.site_xmat[sites][:, :, 2]
  ray = lambda p, v: mjx.ray(env.mjx_model, data, p, v, env.ray_geomgroup)[0]
  dist = jax.vmap(ray)(pnt, vec)
  return jnp.where(dist < 0.0, env.cfg.ray_max, jnp.minimum(dist, env.cfg.ray_max))


@pytest.mark.parametrize("body", ["ant", "ball"])
def test_caster_matches_mjx_ray(bodies, body):
  """On the rollout's states of TIMES, our caster reads what `mjx.ray` reads within MJX_TOL."""
  roll = bodies.rollout(body)
  env = roll.env
  flat = lambda x: x[list(TIMES)].reshape(len(TIMES) * N_ENVS, *x.shape[2:])
  data = jax.tree.map(flat, roll.states.data)
  caster, sites = rays.make_caster(env.mj_model, env.ray_geomgroup), site_ids(env)
  ours = jax.jit(jax.vmap(lambda d: rays.cast_rays(caster, d, sites, env.cfg.ray_max)))(data)
  theirs = jax.jit(jax.vmap(lambda d: mjx_readings(env, d)))(data)
  assert np.mean(np.asarray(theirs) < env.cfg.ray_max) > 0.5
  np.testing.assert_allclose(ours, theirs, atol=MJX_TOL, rtol=0)


@pytest.mark.parametrize("body", BODIES)
def test_rays_match_c_mujoco(bodies, body):
  """`state.obs.rays` equal C MuJoCo's `mj_ray` on the same state, within TOL metres.

  For each state of TIMES and each env of the batch, qpos, qvel and mocap_pos go into an
  MjData that is forwarded in float64; from every site ray_XX, `mj_ray` casts along the site's z
  axis (the third column of site_xmat) with the env's `ray_geomgroup`, static geoms included,
  no body excluded. A miss (-1) reads ray_max and a hit beyond it is clipped to it.

  MJX runs in float32 here, so a grazing ray (see `is_grazing`: it skims a face at a shallow
  angle or passes within ~1e-6 m of an edge) may differ by more than TOL from rounding alone.
  Such rays are excused, and there must be few of them (at most 1 %).
  """
  roll = bodies.rollout(body)
  env, m = roll.env, roll.env.mj_model
  geomgroup = np.array(env.ray_geomgroup, np.uint8)
  sites, ray_max = site_ids(env), env.cfg.ray_max
  checked, excused, worst = 0, 0, 0.0
  for t in TIMES:
    state = roll.at(t)
    for i in range(N_ENVS):
      d = forwarded_mj_data(env, state, i)
      for k, site in enumerate(sites):
        pnt, vec = d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3)[:, 2].copy()
        err = abs(float(state.obs.rays[i, k]) - c_reading(m, d, pnt, vec, geomgroup, ray_max))
        checked += 1
        if err > TOL:
          assert is_grazing(m, d, pnt, vec, geomgroup, ray_max), (
              f"t={t} env={i} ray_{k:02d}: MJX {state.obs.rays[i, k]:.6f} vs C off by {err:.2e}")
          excused += 1
        else:
          worst = max(worst, err)
  assert excused <= 0.01 * checked, f"{excused} of {checked} rays grazing"
  assert worst <= TOL


@pytest.mark.parametrize("body", BODIES)
def test_rays_see_something(bodies, body):
  """The comparison above is not vacuous: most rays hit a wall or the floor within range."""
  rays = bodies.rollout(body).states.obs.rays
  ray_max = bodies.rollout(body).env.cfg.ray_max
  assert rays.shape == (N_STEPS + 1, N_ENVS, 60)
  assert np.mean(rays < ray_max) > 0.5
  assert rays.min() > 0.0


@pytest.mark.parametrize("body", BODIES)
def test_ray_fan_runs_left_to_right_over_120_degrees(bodies, body):
  """In the torso frame every ray lies level, ray_00 points 60 deg left (+y), ray_59 60 deg
  right (-y), and the yaws step evenly by 120/59 deg, on reset and after random steps."""
  roll = bodies.rollout(body)
  torso = mujoco.mj_name2id(roll.env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso")
  sites = site_ids(roll.env)
  for t in (0, N_STEPS):
    data = roll.at(t).data
    for i in range(N_ENVS):
      z_world = data.site_xmat[i, sites][:, :, 2]  # (60, 3)
      z_torso = z_world @ data.xmat[i, torso]  # rows are R_torso^T z
      yaw = np.degrees(np.arctan2(z_torso[:, 1], z_torso[:, 0]))
      np.testing.assert_allclose(yaw, np.linspace(60.0, -60.0, 60), atol=1e-3)
      np.testing.assert_allclose(z_torso[:, 2], 0.0, atol=1e-5)
      assert z_torso[0, 1] > 0.86 and z_torso[-1, 1] < -0.86


@pytest.mark.bodies("ball")
def test_ball_end_rays_read_the_side_walls(bodies):
  """Hand-computed at reset: the Ball's ray_00 at heading + 60 deg meets the left side wall
  (y = +3) at (3 - y) / sin(heading + 60 deg), ray_59 the right one at (3 + y) / sin(60 deg -
  heading); the first jutting wall (x >= 2.9) lies beyond both meeting points."""
  roll = bodies.rollout("ball")
  obs, half = roll.at(0).obs, roll.env.cfg.arena.width / 2.0
  y, heading = obs.pos[:, 1].astype(np.float64), obs.heading.astype(np.float64)
  left = (half - y) / np.sin(heading + math.radians(60.0))
  right = (half + y) / np.sin(math.radians(60.0) - heading)
  np.testing.assert_allclose(obs.rays[:, 0], left, atol=1e-4)
  np.testing.assert_allclose(obs.rays[:, -1], right, atol=1e-4)
  assert np.all(np.abs(left - 3.0 / math.sin(math.radians(60.0))) < 0.5)
