"""The walls-corridor environment: one unbatched env in MJX; `jax.vmap` adds the batch.

`reset(key) -> State` and `step(state, action) -> State` (with auto-reset) follow MuJoCo
Playground's API. `advance` is `step` without the auto-reset and `reset_done` is the auto-reset
alone, for callers (the hierarchical rollout) that choose when episodes restart.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from hrljax.envs import arena, minimap, rays
from hrljax.envs.config import EnvConfig
from hrljax.envs.model import build_model, ray_geomgroup
from hrljax.envs.substeps import Substeps
from hrljax.envs.walkers import Walker


@struct.dataclass
class Obs:
  """What the controllers see.

  Attributes:
    rays: (n_rays,) egocentric ray distances in metres, leftmost first (LL).
    proprio: (P,) joint angles, joint velocities, body-frame velocity, gyro, accelerometer
      and, for a free body, torso height and the world's up axis in the torso frame (LL).
    minimap: (H, W) top-down binary window of walls and walker (HL).
    pos: (2,) global x, y of the torso in metres (both).
    heading: () global yaw of the torso in radians (both).
  """

  rays: jax.Array
  proprio: jax.Array
  minimap: jax.Array
  pos: jax.Array
  heading: jax.Array


@struct.dataclass
class EnvInfo:
  """Episode bookkeeping carried in the state.

  Attributes:
    rng: the env's own key, split at every reset.
    layout: () int32 index of the episode's layout in the env's pool.
    step: () int32 env steps taken in the episode.
    terminated: () bool, the episode ended by falling, flipping, leaping (the Ant) or success.
    truncated: () bool, the episode hit the time limit without terminating.
    success: () bool, the walker crossed the goal line at the corridor's end.
    unstable: () bool, the last step's physics went non-finite: the state is the last finite
      one and the episode terminated.
    episode_return: () float32 task return of the episode so far (of the episode that just
      ended, on the step where `done` is set).
  """

  rng: jax.Array
  layout: jax.Array
  step: jax.Array
  terminated: jax.Array
  truncated: jax.Array
  success: jax.Array
  unstable: jax.Array
  episode_return: jax.Array


@struct.dataclass
class State:
  """The full state of one env.

  Attributes:
    data: the `mjx.Data`.
    obs: the observation of `data`.
    reward: () float32 task reward of the last step (forward velocity along x).
    done: () bool, terminated or truncated on the last step.
    info: episode bookkeeping.
  """

  data: mjx.Data
  obs: Obs
  reward: jax.Array
  done: jax.Array
  info: EnvInfo


STATE_FIELDS = ("time", "qpos", "qvel", "act", "history", "qacc_warmstart", "plugin_state",
                "ctrl", "qfrc_applied", "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat",
                "userdata", "sensordata")
"""The `mjx.Data` fields that carry an env from one step to the next: MuJoCo's full physics
state, the solver's warm start, and the sensor readings (those of the acceleration stage are
not recomputed by the kinematics). Every other field is derived: `mjx.step` recomputes it, and
`CorridorEnv` recomputes the positions and velocities it observes (`_sync_kinematics`)."""


def _where_state_fields(mask: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data:
  """`a` with its `STATE_FIELDS` taken from `a` where `mask` (a () bool) else from `b`."""
  return a.replace(**{f: jnp.where(mask, getattr(a, f), getattr(b, f)) for f in STATE_FIELDS})


FINITE_FIELDS = ("qpos", "qvel", "sensordata")
"""The `mjx.Data` fields whose non-finite value makes a physics step unstable: the state the
next step starts from and everything the observation reads."""


def _unstable(d: mjx.Data) -> jax.Array:
  """Whether any of `d`'s `FINITE_FIELDS` holds a NaN or an infinity: () bool."""
  return ~jnp.all(jnp.stack([jnp.all(jnp.isfinite(getattr(d, f))) for f in FINITE_FIELDS]))


def _start_needs_forward(m: mujoco.MjModel) -> bool:
  """Whether a start state needs a full `mjx.forward` for its observation.

  Positions and velocities (all a start observation reads but acceleration-stage sensors) come
  from kinematics alone. An acceleration sensor needs the forward dynamics, unless the walker
  starts at rest, in the air and free of constraints: then it falls freely and the Ant's
  accelerometer reads exactly 0, its value in fresh data. Checked here with C MuJoCo at the
  reference pose (and in the tests at noisy start poses).
  """
  if not np.any(m.sensor_needstage == mujoco.mjtStage.mjSTAGE_ACC):
    return False
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  return d.nefc > 0


def _ids(m: mujoco.MjModel, kind: mujoco.mjtObj, names) -> np.ndarray:
  return np.array([mujoco.mj_name2id(m, kind, n) for n in names], dtype=np.int32)


@struct.dataclass
class RootPose:
  """Where the torso is, read from qpos alone.

  Attributes:
    pos: (3,) world position of the torso's frame, metres.
    up_z: () z component of the torso's up axis (the xmat entry [2, 2]).
  """

  pos: jax.Array
  up_z: jax.Array


def _root_joints(m: mujoco.MjModel,
                 torso: int) -> tuple[int | None, np.ndarray, np.ndarray]:
  """The torso's free joint qpos address (None if it has none), its slide joints' (s,) qpos
  addresses and their (s, 3) axes, after checking that qpos alone gives its pose: it hangs
  from the world with an unrotated frame, and its joints are one free joint or slides followed
  by hinges about z.

  Raises:
    ValueError: for any other torso.
  """
  joints = [j for j in range(m.njnt) if m.jnt_bodyid[j] == torso]
  types = [m.jnt_type[j] for j in joints]
  free, hinge, slide = mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_HINGE, \
      mujoco.mjtJoint.mjJNT_SLIDE
  if m.body_parentid[torso] != 0 or not np.allclose(m.body_quat[torso], [1, 0, 0, 0]):
    raise ValueError("the torso must hang from the world body, unrotated")
  if types == [free]:
    return int(m.jnt_qposadr[joints[0]]), np.zeros(0, np.int32), np.zeros((0, 3))
  n_slide = sum(t == slide for t in types)
  yaw_only = all(t == hinge and np.allclose(m.jnt_axis[j], [0, 0, 1])
                 for j, t in zip(joints[n_slide:], types[n_slide:]))
  if free in types or not yaw_only or any(t != slide for t in types[:n_slide]):
    raise ValueError("the torso's joints must be one free joint, or slides then yaw hinges")
  slides = np.array(joints[:n_slide], np.int32)
  return None, m.jnt_qposadr[slides], m.jnt_axis[slides].reshape(-1, 3)


class CorridorEnv:
  """The walls corridor with one walker. Build it with `hrljax.envs.make_env` (which validates
  the config; `make_train` validates it as part of the training config).

  Attributes:
    cfg: the environment config.
    walker: the body.
    layouts: which pool reset draws layouts from: 'train', the held-out 'eval', or 'fresh'
      (layouts no run trains or evaluates on while training; `arena.SPLITS`).
    mj_model: the compiled `mujoco.MjModel`.
    mjx_model: the same model on the device.
    substeps: the physics of one control step (`Substeps`, `mjx.Data -> mjx.Data`); an
      experiment may swap in another callable of that signature before anything is traced
      (`experiments/substeps_ab.py`).
    ray_geomgroup: the 6-entry geom-group mask the rays use.

  `batch_size` is the number of envs one `jax.vmap` steps together; only Warp physics
  (`cfg.physics`) reads it, to size the contact pool its vmapped worlds share (`Substeps`).
  """

  def __init__(self, cfg: EnvConfig, walker: Walker, layouts: str = "train",
               batch_size: int = 1):
    if layouts not in arena.SPLITS:
      raise ValueError(f"layouts must be one of {', '.join(arena.SPLITS)}, got {layouts!r}")
    self.cfg, self.walker, self.layouts = cfg, walker, layouts
    self.mj_model = build_model(cfg, walker)
    self.substeps = Substeps(self.mj_model, cfg.n_substeps, cfg.physics, batch_size)
    self.mjx_model = self.substeps.model
    self.ray_geomgroup = ray_geomgroup()
    self._ray_caster = rays.make_caster(self.mj_model, self.ray_geomgroup)
    m = self.mj_model
    self._ray_sites = _ids(m, mujoco.mjtObj.mjOBJ_SITE, [f"ray_{i:02d}" for i in range(cfg.n_rays)])
    self._torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")
    self._free_adr, self._slide_adr, self._slide_axes = _root_joints(m, self._torso)
    joints = _ids(m, mujoco.mjtObj.mjOBJ_JOINT, walker.angle_joints)
    self._angle_adr = m.jnt_qposadr[joints] if len(joints) else np.zeros(0, np.int32)
    joints = _ids(m, mujoco.mjtObj.mjOBJ_JOINT, walker.velocity_joints)
    self._vel_adr = m.jnt_dofadr[joints]
    hinge = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
             and m.jnt_bodyid[j] != self._torso]
    self._hinge_adr = m.jnt_qposadr[np.array(hinge, np.int32)] if hinge else np.zeros(0, np.int32)
    walls = _ids(m, mujoco.mjtObj.mjOBJ_BODY, [f"wall_{i}" for i in range(cfg.arena.n_walls)])
    self._wall_mocap = m.body_mocapid[walls]
    self._proxy_mocap = int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY,
                                                             "wall_proxy")])
    pool = arena.make_layouts(cfg.arena, layouts)
    self.pool = pool
    self._pool_centres = jax.vmap(lambda l: arena.wall_centres(l, cfg.arena))(pool)
    self._pool_maps = jax.jit(jax.vmap(lambda l: minimap.course_map(l, cfg)))(pool)
    self._data0 = self.substeps.make_data()
    self._start_needs_forward = _start_needs_forward(m)

  @property
  def action_size(self) -> int:
    """Number of actuators; actions lie in [-1, 1]."""
    return self.walker.action_size

  @property
  def pool_size(self) -> int:
    """Number of layouts reset draws from."""
    return int(self._pool_centres.shape[0])

  def reset(self, key: jax.Array) -> State:
    """Starts an episode on a layout drawn from the pool by `key`, at a noisy start pose."""
    data, layout, rng = self._fresh(key)
    data = self._sync_kinematics(data)
    zero = jnp.zeros((), bool)
    info = EnvInfo(rng=rng, layout=layout, step=jnp.zeros((), jnp.int32), terminated=zero,
                   truncated=zero, success=zero, unstable=zero, episode_return=jnp.zeros(()))
    return State(data=data, obs=self._observe(data, layout), reward=jnp.zeros(()), done=zero,
                 info=info)

  def step(self, state: State, action: jax.Array) -> State:
    """`advance`, then auto-reset: a finished episode's state comes back with the next
    episode's data and observation, and the finishing step's reward, flags and return.

    Equal to `reset_done(advance(state, action))`, but runs the kinematics and observes once,
    of the data kept: the reward and flags read the torso's pose from qpos, a finished
    episode's state fields are swapped for the fresh start's, and then the kinematics of
    whichever state is kept are computed.
    """
    d, reward, done, info = self._transition(state, action)
    d, info = self._swap_in_fresh(done, d, info)
    with jax.named_scope("kinematics"):
      d = self._sync_kinematics(d)
    return State(data=d, obs=self._observe(d, info.layout), reward=reward, done=done, info=info)

  def advance(self, state: State, action: jax.Array) -> State:
    """One control step of `control_dt` seconds, with no auto-reset.

    Args:
      state: the current state; if its `done` is set, the step starts a new count of the
        episode's steps and return (as after an auto-reset).
      action: (action_size,) controls, clipped to [-1, 1].

    Returns:
      The next state; `reward` is the forward velocity along x times the reward weight.
    """
    d, reward, done, info = self._transition(state, action)
    with jax.named_scope("kinematics"):
      d = self._sync_kinematics(d)
    return State(data=d, obs=self._observe(d, state.info.layout), reward=reward, done=done,
                 info=info)

  def _transition(self, state: State, action: jax.Array):
    """`advance` without the kinematics and the observation: (data, reward, done, info) of the
    next state; reward and flags read the torso's pose from qpos.

    A step whose physics goes non-finite (`_unstable`) keeps the state fields it started from,
    so that nothing non-finite is observed, and ends the episode (terminated, `unstable`, zero
    reward); the rollout resets it at the block's end.
    """
    cfg = self.cfg
    x_before = self.root_pose(state.data.qpos).pos[0]
    with jax.named_scope("physics"):
      d = self.physics_step(state.data, action, state.info.layout)
    unstable = _unstable(d)
    d = _where_state_fields(~unstable, d, state.data)
    pose = self.root_pose(d.qpos)
    x_after = pose.pos[0]
    reward = cfg.forward_reward_weight * (x_after - x_before) / cfg.control_dt
    success = (x_after >= cfg.arena.goal_x) & ~unstable
    terminated = self._fallen(pose) | success | unstable
    step = jnp.where(state.done, 0, state.info.step) + 1
    truncated = (step >= cfg.time_limit) & ~terminated
    info = state.info.replace(
        step=step, terminated=terminated, truncated=truncated, success=success,
        unstable=unstable,
        episode_return=jnp.where(state.done, 0.0, state.info.episode_return) + reward)
    return d, reward, terminated | truncated, info

  def physics_step(self, data: mjx.Data, action: jax.Array, layout: jax.Array) -> mjx.Data:
    """The physics of one control step: clips `action` (action_size,) to [-1, 1], moves the
    wall proxy onto the wall nearest the torso on `layout`, then runs `cfg.n_substeps` steps
    (`Substeps`: sensors computed in the last one only)."""
    d = data.replace(ctrl=jnp.clip(action, -1.0, 1.0),
                     mocap_pos=self._place_proxy(data.mocap_pos,
                                                 self.root_pose(data.qpos).pos[0], layout))
    return self.substeps(d)

  def _sync_kinematics(self, d: mjx.Data) -> mjx.Data:
    """Recomputes the positions, COM velocities and position/velocity sensors of `d`'s own qpos
    and qvel.

    `mjx.step` (like `mj_step`) leaves them at the state before its last integration, one
    timestep behind qpos; rays, minimap, pose, reward and termination read them, so they must
    describe the state returned. Contacts, constraint forces and the accelerometer stay those
    of the last substep; the dynamics are unchanged, as the next `mjx.step` recomputes all of it.

    MJX's Warp implementation has no `com_vel`, `sensor_pos` or `sensor_vel` (they raise
    'requires JAX backend implementation'), so on Warp this is a full `mjx.forward`: the same
    positions, velocities and sensors, and contacts and the accelerometer of the state returned
    as well (the one difference from 'jax': the Ant's accelerometer reading).
    """
    m = self.mjx_model
    if self.cfg.physics == "warp":
      return mjx.forward(m, d)
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.sensor_pos(m, d)
    d = mjx.com_vel(m, d)
    return mjx.sensor_vel(m, d)

  def root_pose(self, qpos: jax.Array) -> RootPose:
    """The torso's pose from `qpos` (nq,) alone, as `mjx.kinematics` would compute it."""
    if self._free_adr is not None:
      a = self._free_adr
      w, x, y, z = qpos[a + 3], qpos[a + 4], qpos[a + 5], qpos[a + 6]
      up_z = (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)
      return RootPose(pos=qpos[a:a + 3], up_z=up_z)
    pos = jnp.asarray(self.mj_model.body_pos[self._torso], jnp.float32)
    pos = pos + qpos[self._slide_adr] @ jnp.asarray(self._slide_axes, jnp.float32)
    return RootPose(pos=pos, up_z=jnp.ones(()))

  def where(self, mask: jax.Array, a: State, b: State) -> State:
    """`a` where `mask` (a () bool) else `b`: the data's state fields (`STATE_FIELDS`), the
    observation, reward, flags and bookkeeping. The data's derived fields come from `a`:
    nothing reads them before they are recomputed (`advance` and `step` read the state fields,
    and compute the kinematics before observing)."""
    obs, reward, done, info = jax.tree.map(lambda x, y: jnp.where(mask, x, y),
                                           (a.obs, a.reward, a.done, a.info),
                                           (b.obs, b.reward, b.done, b.info))
    return State(data=_where_state_fields(mask, a.data, b.data), obs=obs, reward=reward,
                 done=done, info=info)

  def reset_done(self, state: State) -> State:
    """Where `state.done`, swaps in a fresh episode's data, observation and layout."""
    d, info = self._swap_in_fresh(state.done, state.data, state.info)
    d = self._sync_kinematics(d)
    obs = jax.tree.map(lambda a, b: jnp.where(state.done, a, b), self._observe(d, info.layout),
                       state.obs)
    return state.replace(data=d, obs=obs, info=info)

  def _swap_in_fresh(self, done: jax.Array, data: mjx.Data,
                     info: EnvInfo) -> tuple[mjx.Data, EnvInfo]:
    """Where `done`, a fresh episode's start state fields, layout and rng key replace `data`'s
    and `info`'s; elsewhere the rng key moves on. The auto-reset of `step` and `reset_done`;
    the kinematics of the data returned are left to the caller."""
    rng, key = jax.random.split(info.rng)
    with jax.named_scope("auto_reset"):
      fresh, layout, fresh_rng = self._fresh(key)
      data = _where_state_fields(~done, data, fresh)
    return data, info.replace(rng=jnp.where(done, fresh_rng, rng),
                              layout=jnp.where(done, layout, info.layout))

  def _fresh(self, key: jax.Array) -> tuple[mjx.Data, jax.Array, jax.Array]:
    """A new episode's start data, its layout index drawn from the pool and its rng key."""
    key_layout, key_pose, rng = jax.random.split(key, 3)
    layout = jax.random.randint(key_layout, (), 0, self.pool_size)
    return self._start_data(key_pose, layout), layout, rng

  def _start_data(self, key: jax.Array, layout: jax.Array) -> mjx.Data:
    """mjx.Data at the start pose with the layout's walls in place; its kinematics are left to
    the caller, unless the walker starts in contact with an acceleration sensor (then it is
    fully forwarded)."""
    cfg, m = self.cfg, self.mj_model
    key_xy, key_yaw, key_joint = jax.random.split(key, 3)
    xy = jax.random.uniform(key_xy, (2,), minval=-cfg.init_pos_noise, maxval=cfg.init_pos_noise)
    yaw = jax.random.uniform(key_yaw, (), minval=-cfg.init_heading_noise,
                             maxval=cfg.init_heading_noise)
    qpos = jnp.asarray(m.qpos0)
    if self.walker.free_root:
      qpos = qpos.at[0:2].set(xy).at[3:7].set(
          jnp.array([jnp.cos(yaw / 2), 0.0, 0.0, jnp.sin(yaw / 2)]))
    else:
      qpos = qpos.at[0:2].set(xy).at[3].set(yaw)
    noise = jax.random.uniform(key_joint, self._hinge_adr.shape, minval=-cfg.init_joint_noise,
                               maxval=cfg.init_joint_noise)
    qpos = qpos.at[self._hinge_adr].add(noise)
    mocap = self._data0.mocap_pos.at[self._wall_mocap].set(self._pool_centres[layout])
    mocap = self._place_proxy(mocap, self.root_pose(qpos).pos[0], layout)
    d = self._data0.replace(qpos=qpos, mocap_pos=mocap)
    if self._start_needs_forward:
      return mjx.forward(self.mjx_model, d)
    return d

  def _place_proxy(self, mocap_pos: jax.Array, x: jax.Array, layout: jax.Array) -> jax.Array:
    """Moves the collision proxy onto the wall whose centre line is nearest to `x`."""
    centres = self._pool_centres[layout]
    nearest = jnp.argmin(jnp.abs(centres[:, 0] - x))
    return mocap_pos.at[self._proxy_mocap].set(centres[nearest])

  def _fallen(self, pose: RootPose) -> jax.Array:
    """Whether the torso touched the ground, flipped over or leapt above the walker's height
    bound: () bool."""
    fallen = jnp.zeros((), bool)
    if self.walker.min_torso_height is not None:
      fallen |= pose.pos[2] < self.walker.min_torso_height
    if self.walker.max_torso_height is not None:
      fallen |= pose.pos[2] > self.walker.max_torso_height
    if self.walker.terminate_on_flip:
      fallen |= pose.up_z < 0.0
    return fallen

  def _observe(self, d: mjx.Data, layout: jax.Array) -> Obs:
    """The observation of `d` on layout `layout`."""
    cfg = self.cfg
    xmat = d.xmat[self._torso]
    pos = d.xpos[self._torso, :2]
    parts = [d.qpos[self._angle_adr], d.qvel[self._vel_adr], d.sensordata]
    if self.walker.free_root:
      parts += [d.xpos[self._torso, 2:3], xmat[2, :]]
    with jax.named_scope("rays"):
      ray_dist = rays.cast_rays(self._ray_caster, d, self._ray_sites, cfg.ray_max)
    with jax.named_scope("minimap"):
      view = minimap.minimap(self._pool_maps[layout], pos, cfg)
    obs = Obs(
        rays=ray_dist,
        proprio=jnp.concatenate(parts),
        minimap=view,
        pos=pos,
        heading=jnp.arctan2(xmat[1, 0], xmat[0, 0]))
    return jax.tree.map(lambda x: jnp.nan_to_num(x.astype(jnp.float32)), obs)
