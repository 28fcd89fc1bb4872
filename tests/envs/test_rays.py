"""Rays: the MJX casts in `state.obs.rays` against C MuJoCo's `mj_ray`, and the fan's geometry."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from hrljax.envs import BODIES
from .rollouts import N_ENVS, N_STEPS

TOL = 1e-4
"""Largest allowed difference between an MJX and a C MuJoCo ray reading, metres."""
PROBE = 1e-6
"""Shift (metres) and tilt (radians) of the probes that tell a grazing ray."""
TIMES = (0, 10, 50, 120, N_STEPS)
"""Rollout steps whose states are compared (0 is the reset state)."""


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
