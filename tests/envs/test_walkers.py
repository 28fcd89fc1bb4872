"""The bodies and their damage: inverted Ball actuators, welded Ant legs, action sizes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hrljax.envs import BODIES, get_walker, make_config
from hrljax.envs.model import build_model
from hrljax.envs.walkers import LEG_NAMES

RETRACE_STEPS = 50
"""Env steps (2.5 s) over which the damaged Ball is compared with the Ball."""
KEPT_LEGS = {"ant": LEG_NAMES, "ant-3legs": ("front_left", "front_right", "back_left"),
             "ant-2legs": ("front_left", "front_right"), "ant-1leg": ("front_left",)}
"""Hand-listed: the legs each Ant keeps (walkers.WALKERS welds the others)."""


def _model(body: str) -> mujoco.MjModel:
  return build_model(make_config("short"), get_walker(body))


def test_action_sizes():
  """Hand-listed: Ball 2 (roll, steer), Ant 8, and two fewer per welded leg."""
  expected = {"ball": 2, "damaged-ball": 2, "ant": 8, "ant-3legs": 6, "ant-2legs": 4,
              "ant-1leg": 2}
  assert set(expected) == set(BODIES)
  for body, size in expected.items():
    assert get_walker(body).action_size == size
    assert _model(body).nu == size


@pytest.mark.parametrize("body", sorted(KEPT_LEGS))
def test_welded_legs_have_no_joints_or_motors(body):
  """A kept leg has its hip and ankle hinges and motors; a welded leg has neither, so the model
  has the free joint plus two hinges per kept leg."""
  m = _model(body)
  for leg in LEG_NAMES:
    for kind in ("hip", "ankle"):
      name = f"{kind}_{leg}"
      has = leg in KEPT_LEGS[body]
      assert (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0) == has, name
      assert (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name) >= 0) == has, name
  assert m.njnt == 1 + 2 * len(KEPT_LEGS[body])
  assert m.nq == 7 + 2 * len(KEPT_LEGS[body])


def _shin_pose(m: mujoco.MjModel, xpos: np.ndarray, xmat: np.ndarray, leg: str) -> np.ndarray:
  """(..., 3, 4) pose [R | p] of the leg's shin in the torso frame, from body poses xpos
  (..., nbody, 3) and xmat (..., nbody, 3, 3)."""
  torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
  shin = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{leg}_shin")
  rot_t = xmat[..., torso, :, :]
  rel_rot = np.einsum("...ji,...jk->...ik", rot_t, xmat[..., shin, :, :])  # R_torso^T R_shin
  rel_pos = np.einsum("...ji,...j->...i", rot_t, xpos[..., shin, :] - xpos[..., torso, :])
  return np.concatenate([rel_rot, rel_pos[..., None]], axis=-1)


@pytest.mark.parametrize("body", ["ant-3legs", "ant-2legs", "ant-1leg"])
def test_welded_legs_do_not_move(bodies, body):
  """Over the random-action rollout, each welded leg's shin keeps its standing pose relative to
  the torso (as at qpos0 in C MuJoCo), while every kept leg's shin moves by over 0.05."""
  roll = bodies.rollout(body)
  m = roll.env.mj_model
  d0 = mujoco.MjData(m)
  mujoco.mj_forward(m, d0)
  data = roll.states.data
  for leg in LEG_NAMES:
    standing = _shin_pose(m, d0.xpos, d0.xmat.reshape(-1, 3, 3), leg)
    poses = _shin_pose(m, data.xpos, data.xmat, leg)  # (T + 1, N, 3, 4)
    motion = np.abs(poses - standing).max()
    if leg in KEPT_LEGS[body]:
      assert motion > 0.05, leg
    else:
      assert motion < 1e-4, leg


@pytest.mark.bodies("ball", "damaged-ball")
def test_damaged_ball_retraces_ball_under_negated_controls(bodies):
  """From the same reset key, the damaged Ball (every gear inverted) given the negated actions
  follows the Ball's whole state (qpos) to 1e-6 over RETRACE_STEPS steps, and the Ball really
  travels (over 0.1 m)."""
  ball, damaged = bodies.rollout("ball"), bodies.rollout("damaged-ball")
  np.testing.assert_array_equal(damaged.actions[:, 0], -ball.actions[:, 0])
  qpos_ball = ball.states.data.qpos[:RETRACE_STEPS + 1, 0]
  qpos_damaged = damaged.states.data.qpos[:RETRACE_STEPS + 1, 0]
  np.testing.assert_allclose(qpos_damaged, qpos_ball, rtol=0.0, atol=1e-6)
  travel = np.linalg.norm(qpos_ball[:, :2] - qpos_ball[0, :2], axis=-1).max()
  assert travel > 0.1


@pytest.mark.bodies("ball", "damaged-ball")
def test_damaged_ball_departs_under_the_same_controls(bodies):
  """From the same reset key, the damaged Ball given the Ball's own actions starts where the
  Ball starts but is over 0.1 m away from it within RETRACE_STEPS steps."""
  ball, damaged = bodies.rollout("ball"), bodies.rollout("damaged-ball")
  np.testing.assert_array_equal(damaged.actions[:, 3], ball.actions[:, 0])
  pos_ball = ball.states.obs.pos[:RETRACE_STEPS + 1, 0]
  pos_damaged = damaged.states.obs.pos[:RETRACE_STEPS + 1, 3]
  np.testing.assert_array_equal(pos_damaged[0], pos_ball[0])
  assert np.linalg.norm(pos_damaged - pos_ball, axis=-1).max() > 0.1
