"""CorridorEnv smoke and episode logic: jitted reset/step, shapes, rewards, flags and layouts."""

from __future__ import annotations

import dataclasses

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from hrljax.envs import BODIES, arena, make_config, make_env
from .rollouts import N_ENVS, N_STEPS, reset_keys, to_numpy

PROPRIO_SIZE = {"ball": 8, "damaged-ball": 8, "ant": 29, "ant-3legs": 25, "ant-2legs": 21,
                "ant-1leg": 17}
"""Hand-computed: joint angles + joint velocities + velocimeter (3) + gyro (3), and for the
free-rooted Ant accelerometer (3) + torso height (1) + up axis (3); the Ball has no angles
and 2 velocities (roll, steer), each Ant 2 hinges per kept leg."""


def _leaf_specs(tree) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
  """{path: (shape, dtype)} of every leaf."""
  return {jax.tree_util.keystr(path): (np.shape(x), np.asarray(x).dtype)
          for path, x in jax.tree_util.tree_leaves_with_path(tree)}


def test_unknown_body_raises_listing_valid_names():
  """make_env on an unknown body raises ValueError naming every valid body."""
  with pytest.raises(ValueError, match="unknown body 'octopus'") as e:
    make_env("octopus")
  for body in BODIES:
    assert body in str(e.value)


def test_unknown_arena_or_field_raises():
  """An unknown arena lists the valid arenas; a misspelt config field lists the fields."""
  with pytest.raises(ValueError, match="full, short"):
    make_env("ball", arena="maze")
  with pytest.raises(ValueError, match="time_limit"):
    make_env("ball", time_limt=10)


@pytest.mark.parametrize("body", BODIES)
def test_reset_and_step_shapes_and_dtypes(bodies, body):
  """Per env, as documented in corridor.py: rays (60,), proprio (P,), minimap (24, 64), pos
  (2,), heading () float32; reward () float32, done () bool; layout and step () int32, flags ()
  bool, episode_return () float32; reset and step give the same leaves."""
  roll = bodies.rollout(body)
  reset, stepped = roll.at(0), roll.at(N_STEPS)
  f32, b, i32 = np.dtype(np.float32), np.dtype(bool), np.dtype(np.int32)
  expected = {
      "rays": ((60,), f32), "proprio": ((PROPRIO_SIZE[body],), f32),
      "minimap": ((24, 64), f32), "pos": ((2,), f32), "heading": ((), f32)}
  for name, (shape, dtype) in expected.items():
    x = getattr(stepped.obs, name)
    assert (x.shape[1:], x.dtype) == (shape, dtype), name
  info = {"layout": i32, "step": i32, "terminated": b, "truncated": b, "success": b,
          "episode_return": f32}
  for name, dtype in info.items():
    x = getattr(stepped.info, name)
    assert (x.shape, x.dtype) == ((N_ENVS,), dtype), name
  assert (stepped.reward.shape, stepped.reward.dtype) == ((N_ENVS,), f32)
  assert (stepped.done.shape, stepped.done.dtype) == ((N_ENVS,), b)
  assert (stepped.info.rng.shape, stepped.info.rng.dtype) == ((N_ENVS, 2), np.uint32)
  assert _leaf_specs(reset) == _leaf_specs(stepped)


@pytest.mark.parametrize("body", BODIES)
def test_no_nan_over_random_rollout(bodies, body):
  """Every float of every state over N_STEPS random-action steps of N_ENVS envs is finite,
  and the walker stays in the corridor."""
  roll = bodies.rollout(body)
  for path, x in jax.tree_util.tree_leaves_with_path(roll.states):
    if np.issubdtype(x.dtype, np.floating):
      assert np.all(np.isfinite(x)), jax.tree_util.keystr(path)
  half = roll.env.cfg.arena.width / 2.0
  assert np.all(np.abs(roll.states.obs.pos[..., 1]) < half)


def _yaw(qpos: np.ndarray, free_root: bool) -> np.ndarray:
  """Torso yaw from qpos (..., nq): the steer hinge for the Ball, from the quaternion else."""
  if not free_root:
    return qpos[..., 3]
  w, x, y, z = np.moveaxis(qpos[..., 3:7], -1, 0)
  return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


@pytest.mark.parametrize("body", BODIES)
def test_obs_pose_is_the_current_qpos(bodies, body):
  """obs.pos and obs.heading describe the state's own qpos (not the pose before the last
  physics substep): pos = torso x, y = qpos[0:2] and heading = the torso's yaw."""
  roll = bodies.rollout(body)
  qpos, obs = roll.states.data.qpos.astype(np.float64), roll.states.obs
  np.testing.assert_allclose(obs.pos, qpos[..., :2], atol=1e-5)
  turn = obs.heading - _yaw(qpos, roll.env.walker.free_root)
  np.testing.assert_allclose(np.angle(np.exp(1j * turn)), 0.0, atol=1e-5)


@pytest.mark.parametrize("body", BODIES)
def test_reward_is_forward_displacement_over_control_dt(bodies, body):
  """reward_t = (x_t - x_{t-1}) / control_dt with x = qpos[0], the torso's x, on every step
  that did not end an episode (there the state holds the next episode's start), and
  episode_return sums the rewards since the last done."""
  roll = bodies.rollout(body)
  s, dt = roll.states, roll.env.cfg.control_dt
  x = s.data.qpos[..., 0].astype(np.float64)
  expected = (x[1:] - x[:-1]) / dt
  live = ~s.done[1:]
  np.testing.assert_allclose(s.reward[1:][live], expected[live], atol=1e-4)
  assert np.abs(expected[live]).max() > 0.05  # the walker moves
  carried = np.where(s.done[:-1], 0.0, s.info.episode_return[:-1])
  np.testing.assert_allclose(s.info.episode_return[1:], carried + s.reward[1:], atol=1e-4)
  np.testing.assert_array_equal(s.info.episode_return[0], 0.0)


@pytest.mark.bodies("ball")
def test_same_key_same_everything_and_determinism(bodies):
  """Envs 0 and 3 share a reset key and actions: their whole states agree at every step."""
  states = bodies.rollout("ball").states
  for path, x in jax.tree_util.tree_leaves_with_path(states):
    np.testing.assert_array_equal(x[:, 0], x[:, 3], err_msg=jax.tree_util.keystr(path))


@pytest.mark.bodies("ball")
def test_layouts_differ_between_keys(bodies):
  """32 distinct reset keys draw at least 25 distinct layouts of the 256 (birthday bound:
  about 30 expected), and each reset places the walls of its layout: the wall bodies' mocap
  positions are `wall_centres` of that pool entry."""
  jitted = bodies.jitted("ball")
  env = jitted.env
  keys = jax.random.split(jax.random.PRNGKey(1), 8 * N_ENVS).reshape(8, N_ENVS, 2)
  layouts, mocaps = [], []
  for batch in keys:
    state = to_numpy(jitted.reset(batch))
    layouts.append(state.info.layout)
    mocaps.append(state.data.mocap_pos[:, :env.cfg.arena.n_walls])
  layouts, mocaps = np.concatenate(layouts), np.concatenate(mocaps)
  assert len(set(layouts.tolist())) >= 25
  centres = np.asarray(jax.vmap(lambda l: arena.wall_centres(l, env.cfg.arena))(env.pool))
  np.testing.assert_allclose(mocaps, centres[layouts], atol=1e-6)
  other = int(np.argmax(layouts != layouts[0]))
  assert layouts[other] != layouts[0]
  assert np.abs(mocaps[other] - mocaps[0]).max() > 0.01


@pytest.mark.bodies("ball")
def test_layout_repeats_for_the_same_key(bodies):
  """Resetting twice with the same keys gives the same states, leaf for leaf."""
  jitted = bodies.jitted("ball")
  a, b = to_numpy(jitted.reset(reset_keys())), to_numpy(jitted.reset(reset_keys()))
  jax.tree.map(np.testing.assert_array_equal, a, b)
  assert a.info.layout[0] == a.info.layout[3] != a.info.layout[1]


def _coinciding(a: arena.Layout, b: arena.Layout) -> int:
  """Number of (i, j) pairs with a[i] and b[j] equal to 1e-6 in every field."""
  same = None
  for fa, fb in zip((a.wall_x, a.side, a.coverage), (b.wall_x, b.side, b.coverage)):
    fa, fb = np.asarray(fa), np.asarray(fb)
    eq = np.all(np.abs(fa[:, None] - fb[None]) < 1e-6, axis=-1)
    same = eq if same is None else same & eq
  return int(same.sum())


@pytest.mark.bodies("ball")
def test_the_three_pools_never_coincide(bodies):
  """The held-out pool and the fresh one (`hrljax.evaluate`'s) share no layout with the
  training pool or with each other, on the short arena (the envs' own `pool`, which is
  `arena.make_layouts` of their split) and on the full one; each pool has the configured
  size, no repeated entry, and walls at least spacing_range[0] apart."""
  train = bodies.jitted("ball").env
  held_out = make_env("ball", layouts="eval", arena="short")
  fresh = make_env("ball", layouts="fresh", arena="short")
  a = train.cfg.arena
  assert (train.layouts, held_out.layouts, fresh.layouts) == ("train", "eval", "fresh")
  assert (train.pool_size, held_out.pool_size, fresh.pool_size) == (
      a.train_pool_size, a.eval_pool_size, a.eval_pool_size)
  jax.tree.map(np.testing.assert_array_equal, held_out.pool, arena.make_layouts(a, "eval"))
  jax.tree.map(np.testing.assert_array_equal, fresh.pool, arena.make_layouts(a, "fresh"))
  full = make_config("full").arena
  pools = [(train.pool, held_out.pool, fresh.pool, a),
           (*(arena.make_layouts(full, s) for s in arena.SPLITS), full)]
  for train_pool, eval_pool, fresh_pool, a in pools:
    assert _coinciding(train_pool, eval_pool) == 0
    assert _coinciding(train_pool, fresh_pool) == 0
    assert _coinciding(eval_pool, fresh_pool) == 0
    assert _coinciding(train_pool, train_pool) == a.train_pool_size
    assert _coinciding(eval_pool, eval_pool) == a.eval_pool_size
    assert _coinciding(fresh_pool, fresh_pool) == a.eval_pool_size
    gaps = np.diff(np.asarray(fresh_pool.wall_x), axis=-1)
    assert np.diff(np.asarray(train_pool.wall_x), axis=-1).min() >= a.spacing_range[0] - 1e-5
    assert gaps.min() >= a.spacing_range[0] - 1e-5
  with pytest.raises(ValueError, match="layouts must be one of train, eval, fresh, got 'test'"):
    make_env("ball", layouts="test", arena="short")


def _editable(state):
  """A writable numpy copy of a batched state, to edit leaves per env in place."""
  return jax.tree.map(np.array, state)


def _torso(env) -> int:
  """Body id of the walker's torso."""
  return mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso")


@pytest.mark.bodies("ball")
def test_truncation_success_and_auto_reset(bodies):
  """From a mid-rollout Ball batch: env 0 two steps and env 1 one step before the time limit,
  env 2 moved past the goal, env 3 untouched. One zero-action step truncates env 1 and ends env
  2 with success (terminated, not truncated); both come back auto-reset at a fresh start, with
  the finishing step's count and return. A second step truncates env 0 and restarts the
  counts of envs 1 and 2."""
  jitted = bodies.jitted("ball")
  cfg = jitted.env.cfg
  limit, zero = cfg.time_limit, np.zeros((N_ENVS, 2), np.float32)
  state = _editable(bodies.rollout("ball").at(10))
  state.info.step[:2] = limit - 2, limit - 1
  state.data.qpos[2, 0] = cfg.arena.goal_x + 0.5  # slide_x: the torso's x
  one = to_numpy(jitted.step(state, zero))
  np.testing.assert_array_equal(one.info.truncated, [False, True, False, False])
  np.testing.assert_array_equal(one.info.success, [False, False, True, False])
  np.testing.assert_array_equal(one.info.terminated, [False, False, True, False])
  np.testing.assert_array_equal(one.done, [False, True, True, False])
  np.testing.assert_array_equal(one.info.step, [limit - 1, limit, 11, 11])
  for i in (1, 2):  # fresh episodes: start pose, at rest
    assert np.all(np.abs(one.obs.pos[i]) <= cfg.init_pos_noise)
    np.testing.assert_array_equal(one.data.qvel[i], 0.0)
  np.testing.assert_allclose(one.info.episode_return, state.info.episode_return + one.reward,
                             atol=1e-4)
  two = to_numpy(jitted.step(one, zero))
  np.testing.assert_array_equal(two.info.truncated, [True, False, False, False])
  np.testing.assert_array_equal(two.done, [True, False, False, False])
  np.testing.assert_array_equal(two.info.step, [limit, 1, 1, 12])
  np.testing.assert_allclose(two.info.episode_return[1:3], two.reward[1:3], atol=1e-6)


@pytest.mark.bodies("ant")
def test_ant_flip_terminates(bodies):
  """An Ant turned upside down (quaternion (0, 1, 0, 0), legs in the air) terminates on the
  next step without success or truncation and comes back upright at a fresh start."""
  jitted = bodies.jitted("ant")
  state = _editable(bodies.rollout("ant").at(5))
  state.data.qpos[1, 2:7] = 1.0, 0.0, 1.0, 0.0, 0.0  # z, then the quaternion (w, x, y, z)
  one = to_numpy(jitted.step(state, np.zeros((N_ENVS, 8), np.float32)))
  np.testing.assert_array_equal(one.info.terminated, [False, True, False, False])
  np.testing.assert_array_equal(one.done, [False, True, False, False])
  assert not one.info.success[1] and not one.info.truncated[1]
  assert one.data.xmat[1, _torso(jitted.env), 2, 2] > 0.9
  np.testing.assert_array_equal(one.data.qvel[1], 0.0)


@pytest.mark.bodies("ant")
def test_ant_low_torso_is_fallen(bodies):
  """The Ant's fall test fires when the torso's z is below min_torso_height (0.27) and not at
  its standing height. (Checked on `_fallen` directly: any pose with the torso that low has
  feet in the floor, and the contacts lift it back above 0.27 within one env step.)"""
  env = bodies.jitted("ant").env
  qpos = bodies.rollout("ant").at(0).data.qpos[0].copy()
  assert not bool(env._fallen(env.root_pose(qpos)))
  qpos[2] = env.walker.min_torso_height - 0.01
  assert bool(env._fallen(env.root_pose(qpos)))


@pytest.mark.bodies("ant")
def test_ant_leap_above_the_walls_terminates(bodies):
  """An upright Ant lifted to 1.3 m (above `max_torso_height`, 1 m, and above the 1 m walls)
  terminates on the next step without success, like a fall; one at 0.95 m does not. Its torso
  at the bound still reaches below the walls' top, so it cannot clear a wall without ending."""
  jitted = bodies.jitted("ant")
  env = jitted.env
  assert env.walker.max_torso_height == 1.0
  torso_radius = float(env.mj_model.geom_size[env.mj_model.geom("torso_geom").id, 0])
  assert env.walker.max_torso_height - torso_radius < env.cfg.arena.wall_height
  state = _editable(bodies.rollout("ant").at(5))
  state.data.qpos[1, 2] = 1.3
  state.data.qpos[2, 2] = 0.95
  state.data.qvel[1:3] = 0.0
  one = to_numpy(jitted.step(state, np.zeros((N_ENVS, 8), np.float32)))
  np.testing.assert_array_equal(one.info.terminated, [False, True, False, False])
  assert not one.info.success[1] and not one.info.truncated[1]
  qpos = bodies.rollout("ant").at(0).data.qpos[0].copy()
  qpos[2] = env.walker.max_torso_height + 0.01
  assert bool(env._fallen(env.root_pose(qpos)))


@pytest.mark.bodies("ball")
def test_step_equals_advance_then_reset_done(bodies):
  """`step` (which observes once, of the data it keeps) agrees with `reset_done(advance(.))`
  (which observes both the finished and the fresh state), on a batch where envs 1 and 2 end
  their episode on this step (truncated; pushed past the goal) and envs 0 and 3 go on."""
  jitted = bodies.jitted("ball")
  env, cfg = jitted.env, jitted.env.cfg
  state = _editable(bodies.rollout("ball").at(10))
  state.info.step[1] = cfg.time_limit - 1
  state.data.qpos[2, 0] = cfg.arena.goal_x + 0.5  # slide_x: the torso's x
  action = bodies.rollout("ball").actions[10]
  fused = to_numpy(jitted.step(state, action))
  split = to_numpy(jax.jit(jax.vmap(lambda s, a: env.reset_done(env.advance(s, a))))(
      state, action))
  np.testing.assert_array_equal(fused.done, [False, True, True, False])
  for name in ("obs", "info", "reward", "done"):
    for a, b in zip(jax.tree.leaves(getattr(fused, name)), jax.tree.leaves(getattr(split, name))):
      np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5, err_msg=name)
  np.testing.assert_allclose(fused.data.qpos, split.data.qpos, atol=1e-6)


@pytest.mark.parametrize("body", ["ball", "ant"])
def test_start_without_forward_observes_as_with_it(bodies, body):
  """Start data skip `mjx.forward` (kinematics only): the start observation, the Ant's
  accelerometer included, equals that of the fully forwarded start data."""
  env = bodies.jitted(body).env
  assert not env._start_needs_forward
  layout = 5

  def both(key):
    d = env._sync_kinematics(env._start_data(key, layout))
    return env._observe(d, layout), env._observe(mjx.forward(env.mjx_model, d), layout)

  kin, full = to_numpy(jax.jit(jax.vmap(both))(reset_keys()))
  for a, b in zip(jax.tree.leaves(kin), jax.tree.leaves(full)):
    np.testing.assert_allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("body", [b for b in BODIES if b.startswith("ant")])
def test_ant_starts_in_the_air_free_of_constraints(body):
  """Why the Ant's start needs no forward dynamics: at 200 noisy start poses (the env's
  noise ranges), C MuJoCo finds no contact and no constraint, and the accelerometer reads 0
  (free fall)."""
  env = make_env(body, arena="short")
  m, cfg = env.mj_model, env.cfg
  d = mujoco.MjData(m)
  rng = np.random.default_rng(0)
  acc = next(i for i in range(m.nsensor)
             if m.sensor_type[i] == mujoco.mjtSensor.mjSENS_ACCELEROMETER)
  for _ in range(200):
    d.qpos[:], d.qvel[:], d.ctrl[:] = m.qpos0, 0.0, 0.0
    d.qpos[0:2] = rng.uniform(-cfg.init_pos_noise, cfg.init_pos_noise, 2)
    yaw = rng.uniform(-cfg.init_heading_noise, cfg.init_heading_noise)
    d.qpos[3:7] = np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)
    d.qpos[env._hinge_adr] += rng.uniform(-cfg.init_joint_noise, cfg.init_joint_noise,
                                          len(env._hinge_adr))
    mujoco.mj_forward(m, d)
    assert d.ncon == 0 and d.nefc == 0
    np.testing.assert_allclose(d.sensordata[m.sensor_adr[acc]:m.sensor_adr[acc] + 3], 0.0,
                               atol=1e-9)


@pytest.mark.parametrize("body", BODIES)
def test_root_pose_is_the_kinematics(bodies, body):
  """`root_pose` reads from qpos alone the torso position and up-axis z that `mjx.kinematics`
  computes, on every state of the rollout (free-rooted Ants, slide-rooted Balls)."""
  roll = bodies.rollout(body)
  env, data = roll.env, roll.states.data
  pose = to_numpy(jax.jit(jax.vmap(jax.vmap(env.root_pose)))(data.qpos))
  torso = _torso(env)
  np.testing.assert_allclose(pose.pos, data.xpos[..., torso, :], atol=1e-6)
  np.testing.assert_allclose(pose.up_z, data.xmat[..., torso, 2, 2], atol=1e-6)


@pytest.mark.bodies("ant")
def test_auto_reset_goes_on_like_a_fresh_reset(bodies):
  """`step` swaps only the state fields of a finished episode for the fresh start's: the
  Ant's env 1, truncated while its feet touch the floor, comes back with the observation of
  `reset` of the key the auto-reset drew, and from the same start pose the next three steps
  follow the reset state's bit for bit: nothing of the old episode's contacts leaks in."""
  jitted = bodies.jitted("ant")
  roll = bodies.rollout("ant")
  state = _editable(roll.at(50))
  state.info.step[1] = jitted.env.cfg.time_limit - 1
  one = _editable(jitted.step(state, roll.actions[50]))
  assert one.done[1] and not state.done[1]
  keys = np.array(reset_keys())
  keys[1] = np.asarray(jax.random.split(state.info.rng[1])[1])
  ref = to_numpy(jitted.reset(keys))
  for a, b in zip(jax.tree.leaves(one.obs), jax.tree.leaves(ref.obs)):
    np.testing.assert_allclose(a[1], b[1], atol=1e-6)
  np.testing.assert_allclose(one.data.qpos[1], ref.data.qpos[1], atol=1e-7)
  one.data.qpos[1] = ref.data.qpos[1]  # the start pose, to the last bit (two XLA programs)
  for t in range(51, 54):
    one, ref = to_numpy(jitted.step(one, roll.actions[t])), to_numpy(jitted.step(ref,
                                                                                 roll.actions[t]))
    np.testing.assert_array_equal(one.data.qpos[1], ref.data.qpos[1])
    np.testing.assert_array_equal(one.obs.proprio[1], ref.obs.proprio[1])


@pytest.mark.bodies("ant")
def test_where_keeps_what_the_next_step_reads(bodies):
  """A state made by `where` from the state fields of `b` and the derived fields of another
  state `a` steps exactly as `b` does: the step reads the state fields only."""
  jitted = bodies.jitted("ant")
  roll = bodies.rollout("ant")
  a, b = roll.at(30), roll.at(60)
  held = jax.jit(jax.vmap(jitted.env.where))(np.zeros(N_ENVS, bool), a, b)
  np.testing.assert_array_equal(held.obs.rays, b.obs.rays)
  assert not np.array_equal(held.data.xpos, b.data.xpos)
  x, y = to_numpy(jitted.step(held, roll.actions[60])), roll.at(61)
  for name in ("obs", "reward", "done", "info"):
    for p, q in zip(jax.tree.leaves(getattr(x, name)), jax.tree.leaves(getattr(y, name))):
      np.testing.assert_array_equal(p, q, err_msg=name)
  np.testing.assert_array_equal(x.data.qpos, y.data.qpos)


def test_physics_choice_is_validated(monkeypatch):
  """An unknown physics is refused with the choices; 'warp' without warp-lang with how to
  install it."""
  with pytest.raises(ValueError, match="physics must be one of 'jax', 'warp'"):
    make_config("short", physics="cpp")
  cfg = make_config("short")
  monkeypatch.setattr("importlib.util.find_spec", lambda name: None)
  with pytest.raises(ValueError, match=r"physics='warp' needs warp-lang"):
    dataclasses.replace(cfg, physics="warp").validate()
