"""`python -m hrljax.render` (`make render`): a picture and a video of a walker in the corridor.

Writes into the output folder:
- `layout.png`: the first frame of the rollout, 3D view (walker, its rays, the HL's subgoal as
  an arrow) beside the minimap the HL sees, with the rays projected onto it;
- `rollout.mp4` (H.264 through imageio-ffmpeg; `rollout.gif` with `--format gif` or when no
  ffmpeg is found): `steps` control steps, the minimap inset in the top-left corner.

Without `--run` the walker takes uniform random actions; with `--run DIR` the agent trained in
DIR acts (`hrljax.load_policy`) on held-out layouts. The env is stepped with its jitted `step`;
each frame copies the MJX state into a `mujoco.MjData` and draws it with `mujoco.Renderer`
(headless: `MUJOCO_GL=egl` by default on Linux, `osmesa` also works).
"""

from __future__ import annotations

import os
import sys

if sys.platform.startswith("linux"):
  # Read when mujoco is first imported; EGL renders offscreen without a display (on a GPU or
  # Mesa's software rasteriser), where mujoco's default, GLFW, needs one.
  os.environ.setdefault("MUJOCO_GL", "egl")

import contextlib
import dataclasses
import functools
import warnings
from typing import Any, Iterator, Literal, Protocol

import imageio.v2 as imageio
import imageio_ffmpeg
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import tyro
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

import hrljax
from hrljax.envs import (ARENAS, BODIES, ArenaName, CorridorEnv, EnvConfig, Obs, State,
                         make_config, make_env)
from hrljax.envs.config import check_choices
from hrljax.envs.minimap import map_origin, window_start
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.run import cache
from hrljax.run.errors import UserError, check_writable_dir, parse_flags

RAY_HIT_RGBA = (1.0, 0.35, 0.1, 0.9)
"""Colour of a ray that hits a wall within range, and of its hit marker."""
RAY_MISS_RGBA = (0.3, 0.9, 0.4, 0.35)
"""Colour of a ray that reads `ray_max` (hits nothing)."""
SUBGOAL_RGBA = (0.85, 0.1, 0.85, 1.0)
"""Colour of the subgoal arrow."""
ARROW_HEIGHT = 0.9
"""Height of the subgoal arrow above the torso, metres."""
ARROW_LENGTH = 1.0
"""Length of the subgoal arrow, metres."""


@dataclasses.dataclass(frozen=True)
class RenderConfig:
  """One rendering run. Fields left at None get their default once the run (if any) is read.

  Attributes:
    body: the walker (see `hrljax.envs.BODIES`). Default: the run's body, else 'ball'; with
      `run`, it must be the run's body.
    run: a training run's folder: its agent acts on held-out layouts. Default: random actions.
    member: which population member of the run acts (its index; 0 for a single-seed run).
    arena: the corridor preset. Default: the run's arena, else 'full'.
    seed: seeds the layout, the start pose and the actions.
    steps: control steps (frames) of the video.
    out: folder of the outputs. Default: `<run>/render` with `run`, else `runs/render-<body>`.
    width: pixels of the 3D view (even, at most the model's offscreen buffer, 1280).
    height: pixels of the 3D view (even, at most the model's offscreen buffer, 720).
    fps: frames per second of the video. Default: real time, 1 / control_dt.
    format: 'mp4' (H.264; GIF when no ffmpeg is found) or 'gif'.
    camera: 'follow' tracks the walker from behind and above, looking down the corridor (+x);
      'chase' looks along the walker's heading; 'overhead' looks straight down, +x to the right.
  """

  body: str | None = None
  run: str | None = None
  member: int = 0
  arena: ArenaName | None = None
  seed: int = 0
  steps: int = 200
  out: str | None = None
  width: int = 640
  height: int = 480
  fps: int | None = None
  format: Literal["mp4", "gif"] = "mp4"
  camera: Literal["follow", "chase", "overhead"] = "follow"

  def validate(self) -> None:
    """Raises ValueError with a one-line message on bad input; reads nothing but whether the
    run's folder exists and whether the output folder could be written."""
    if self.body is not None and self.body not in BODIES:
      raise ValueError(f"unknown body {self.body!r}; valid bodies: {', '.join(BODIES)}")
    if self.arena is not None and self.arena not in ARENAS:
      raise ValueError(f"unknown arena {self.arena!r}; valid arenas: {', '.join(ARENAS)}")
    if self.run is not None and not os.path.isdir(self.run):
      what = "is a file, not a folder" if os.path.exists(self.run) else "does not exist"
      raise ValueError(f"run folder {self.run!r} {what}")
    if self.steps < 1 or (self.fps is not None and self.fps < 1):
      raise ValueError(f"steps and fps must be at least 1, got {self.steps} and {self.fps}")
    if min(self.width, self.height) < 16 or self.width % 2 or self.height % 2:
      raise ValueError(f"width and height must be even and at least 16, got "
                       f"{self.width}x{self.height}")
    check_choices(self)
    if self.out is not None:
      try:
        check_writable_dir(self.out, "the output folder")
      except UserError as e:
        raise ValueError(str(e)) from e


class Controller(Protocol):
  """What rendering needs of an agent: `hrljax.load_policy`'s result or `RandomPolicy`."""

  def initial_carry(self) -> Any:
    """The recurrent state before the first step."""

  def act(self, obs: Obs, key: jax.Array, carry: Any) -> tuple[jax.Array, Any]:
    """The (action_size,) action for one env's `obs`, and the next carry."""


@dataclasses.dataclass(frozen=True)
class RandomPolicy:
  """Uniform random actions in [-1, 1]^action_size; carries nothing."""

  action_size: int

  def initial_carry(self) -> tuple[()]:
    return ()

  def act(self, obs: Obs, key: jax.Array, carry: tuple[()]) -> tuple[jax.Array, tuple[()]]:
    del obs
    return jax.random.uniform(key, (self.action_size,), minval=-1.0, maxval=1.0), carry


class Sim:
  """An env and its compiled `step`, the one executable a rollout needs.

  Attributes:
    env: the env.
    step: `jax.jit(env.step)`.
  """

  def __init__(self, env: CorridorEnv):
    self.env = env
    self.step = jax.jit(env.step)
    shapes = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    self._blank = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

  def start(self, key: jax.Array) -> State:
    """A first state of an episode drawn by `key`, through `step`'s auto-reset.

    A blank state on the last step of the time limit truncates when stepped, and the auto-reset
    swaps in `env.reset` of a key split from its `info.rng`; so `reset` needs no executable of
    its own (compiling one would about double the ~25 s compile on CPU). The state comes back
    marked done, as after any auto-reset: the next step starts the episode's counts afresh.

    Raises:
      RuntimeError: if the step did not end the blank episode (the env's time limit changed
        meaning).
    """
    last = jnp.asarray(self.env.cfg.time_limit - 1, jnp.int32)
    blank = self._blank.replace(info=self._blank.info.replace(rng=key, step=last))
    state = self.step(blank, jnp.zeros(self.env.action_size))
    if not bool(state.done):
      raise RuntimeError("stepping a state at the time limit did not end its episode")
    return state


@functools.lru_cache(maxsize=2)
def simulator(body: str, env_cfg: EnvConfig) -> Sim:
  """The `Sim` of `body` on held-out layouts; cached, so renders in one process (tests,
  notebooks) compile the env step once."""
  return Sim(make_env(body, layouts="eval", config=env_cfg))


def _next_geom(scene: mujoco.MjvScene) -> mujoco.MjvGeom:
  """Claims the scene's next free geom; raises RuntimeError when the scene is full."""
  if scene.ngeom >= scene.maxgeom:
    raise RuntimeError(f"the scene's {scene.maxgeom} geoms are used up")
  scene.ngeom += 1
  return scene.geoms[scene.ngeom - 1]


def add_connector(scene: mujoco.MjvScene, kind: mujoco.mjtGeom, width: float, start: np.ndarray,
                  end: np.ndarray, rgba: tuple[float, ...]) -> None:
  """Adds a line (width in pixels) or an arrow (shaft radius in metres) from `start` to `end`,
  both (3,) world points, to the scene."""
  geom = _next_geom(scene)
  mujoco.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                      np.asarray(rgba, np.float32))
  mujoco.mjv_connector(geom, kind, width, np.asarray(start, np.float64),
                       np.asarray(end, np.float64))


def add_sphere(scene: mujoco.MjvScene, pos: np.ndarray, radius: float,
               rgba: tuple[float, ...]) -> None:
  """Adds a sphere of `radius` metres at the (3,) world point `pos` to the scene."""
  mujoco.mjv_initGeom(_next_geom(scene), mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, radius),
                      np.asarray(pos, np.float64), np.eye(3).ravel(), np.asarray(rgba, np.float32))


def ray_segments(data: mujoco.MjData, site_ids: np.ndarray, rays: np.ndarray) -> np.ndarray:
  """(n, 2, 3) start and end of every ray: from site `ray_XX`'s origin along its z axis, as
  far as the (n,) distances `rays` (metres) read."""
  start = data.site_xpos[site_ids]
  direction = data.site_xmat[site_ids].reshape(-1, 3, 3)[:, :, 2]
  return np.stack([start, start + rays[:, None] * direction], axis=1)


def subgoal_arrow(torso: np.ndarray, subgoal: int) -> tuple[np.ndarray, np.ndarray]:
  """Start and end (3,) of the arrow of subgoal index `subgoal` above the (3,) torso point."""
  start = torso + np.array([0.0, 0.0, ARROW_HEIGHT])
  return start, start + ARROW_LENGTH * np.append(SUBGOAL_DIRECTIONS[subgoal], 0.0)


class View:
  """Draws one env's states with `mujoco.Renderer`: the walker, its rays and the subgoal.

  Attributes:
    env: the env whose model is drawn.
    data: the `mujoco.MjData` of the state drawn last.
    renderer: the renderer, `height` x `width` pixels.
  """

  def __init__(self, env: CorridorEnv, width: int, height: int, camera: str):
    m = env.mj_model
    self.env, self.camera_mode = env, camera
    self.data = mujoco.MjData(m)
    self.renderer = mujoco.Renderer(m, height, width)
    self.site_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"ray_{i:02d}")
                              for i in range(env.cfg.n_rays)])
    self.torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso")

  def load(self, state: State) -> None:
    """Copies the MJX state's positions, velocities and wall placements into `data`."""
    d = self.data
    d.qpos[:] = np.asarray(state.data.qpos)
    d.qvel[:] = np.asarray(state.data.qvel)
    d.mocap_pos[:] = np.asarray(state.data.mocap_pos)
    d.mocap_quat[:] = np.asarray(state.data.mocap_quat)
    mujoco.mj_forward(self.env.mj_model, d)

  def camera(self, heading: float) -> mujoco.MjvCamera:
    """A free camera on the torso for the walker's `heading` (radians)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    torso = self.data.xpos[self.torso]
    if self.camera_mode == "overhead":
      cam.lookat[:] = (torso[0] + 3.0, 0.0, 0.0)
      cam.distance, cam.elevation, cam.azimuth = 14.0, -90.0, 90.0
    else:
      azimuth = np.degrees(heading) if self.camera_mode == "chase" else 0.0
      ahead = np.array([np.cos(np.radians(azimuth)), np.sin(np.radians(azimuth)), 0.0])
      cam.lookat[:] = torso + 2.0 * ahead
      cam.distance, cam.elevation, cam.azimuth = 7.0, -30.0, azimuth
    return cam

  def image(self, state: State, subgoal: int | None) -> np.ndarray:
    """(height, width, 3) uint8 picture of `state`, with `subgoal`'s arrow unless None."""
    self.load(state)
    self.renderer.update_scene(self.data, self.camera(float(state.obs.heading)))
    scene = self.renderer.scene
    ray_max = self.env.cfg.ray_max
    rays = np.asarray(state.obs.rays, np.float64)
    for (start, end), dist in zip(ray_segments(self.data, self.site_ids, rays), rays):
      hit = dist < ray_max
      add_connector(scene, mujoco.mjtGeom.mjGEOM_LINE, 2.0, start, end,
                    RAY_HIT_RGBA if hit else RAY_MISS_RGBA)
      if hit:
        add_sphere(scene, end, 0.05, RAY_HIT_RGBA)
    if subgoal is not None:
      add_connector(scene, mujoco.mjtGeom.mjGEOM_ARROW, 0.06,
                    *subgoal_arrow(self.data.xpos[self.torso], subgoal), SUBGOAL_RGBA)
    return self.renderer.render()

  def close(self) -> None:
    """Frees the GL context."""
    self.renderer.close()


def with_minimap_inset(image: np.ndarray, minimap: np.ndarray) -> np.ndarray:
  """`image` with the (H, W) binary minimap pasted, scaled up, into its top-left corner
  (walls dark, framed); unchanged if the inset does not fit."""
  h, w = minimap.shape
  scale = max(1, image.shape[1] // (3 * w))
  inset = np.kron(1.0 - 0.8 * minimap, np.ones((scale, scale)))
  inset = np.pad((255 * inset).astype(np.uint8), 1)  # a black frame
  margin = 4
  if inset.shape[0] + margin > image.shape[0] or inset.shape[1] + margin > image.shape[1]:
    return image
  out = image.copy()
  out[margin:margin + inset.shape[0], margin:margin + inset.shape[1]] = inset[:, :, None]
  return out


def save_png(path: str, image: np.ndarray, state: State, segments: np.ndarray,
             subgoal: int | None, env_cfg: EnvConfig, title: str) -> None:
  """Writes the 3D `image` beside the state's minimap in metres, with the (n, 2, 3) ray
  `segments` and the subgoal (unless None) drawn on it."""
  minimap = np.asarray(state.obs.minimap)
  pos = np.asarray(state.obs.pos)
  cell, (h, w) = env_cfg.minimap_cell, minimap.shape
  x0 = map_origin(env_cfg) + cell * int(window_start(pos[0], env_cfg))
  half = env_cfg.arena.width / 2.0
  fig = Figure(figsize=(13.0, 4.6), dpi=100, layout="constrained")
  ax3d, axmap = fig.subplots(1, 2, width_ratios=[image.shape[1] / image.shape[0], w / h])
  ax3d.imshow(image)
  ax3d.set_axis_off()
  axmap.imshow(minimap, cmap="Greys", vmin=0.0, vmax=1.25, interpolation="nearest",
               extent=(x0, x0 + w * cell, -half, half))
  hits = np.asarray(state.obs.rays) < env_cfg.ray_max
  axmap.add_collection(LineCollection(segments[:, :, :2], linewidths=0.8, colors=[
      RAY_HIT_RGBA if hit else RAY_MISS_RGBA for hit in hits]))
  if subgoal is not None:
    dx, dy = ARROW_LENGTH * SUBGOAL_DIRECTIONS[subgoal]
    axmap.annotate("", xy=(pos[0] + dx, pos[1] + dy), xytext=tuple(pos),
                   arrowprops=dict(color=SUBGOAL_RGBA[:3], width=2.0, headwidth=8.0))
  axmap.set(xlim=(x0, x0 + w * cell), ylim=(-half, half), xlabel="x (m)", ylabel="y (m)",
            title=f"minimap {h}x{w} (HL input), rays projected")
  fig.suptitle(title)
  fig.savefig(path)


def play(sim: Sim, policy: Controller, key: jax.Array, steps: int,
         hierarchical: bool) -> Iterator[tuple[State, int | None]]:
  """The first `steps` states of a rollout of `policy` from `sim.start` (past an episode's end
  the auto-reset goes on and the policy starts afresh), each with the subgoal index the HL
  holds when acting in it (None unless `hierarchical`)."""
  key_start, key_act = jax.random.split(key)
  state = sim.start(key_start)
  for t in range(steps):
    if bool(state.done):  # the state starts an episode
      carry = policy.initial_carry()
    action, carry = policy.act(state.obs, jax.random.fold_in(key_act, t), carry)
    yield state, int(carry.subgoal) if hierarchical else None
    state = sim.step(state, action)


@contextlib.contextmanager
def _ffmpeg_subprocess() -> Iterator[None]:
  """Silences JAX's warning on `os.fork` while imageio starts ffmpeg: the child execs at once,
  running none of the parent's (multithreaded) Python."""
  with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
    yield


def video_format(requested: str) -> str:
  """`requested`, or 'gif' when 'mp4' is requested and imageio-ffmpeg finds no ffmpeg."""
  if requested == "mp4":
    try:
      with _ffmpeg_subprocess():
        imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
      print("warning: no ffmpeg found; writing a GIF instead", file=sys.stderr)
      return "gif"
  return requested


def open_video(path: str, fps: int) -> Any:
  """An imageio writer of `path` (.mp4: H.264 in yuv420p; .gif: looping) taking uint8 frames."""
  if path.endswith(".mp4"):
    return imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                              macro_block_size=1, ffmpeg_log_level="error")
  return imageio.get_writer(path, mode="I", duration=1000.0 / fps, loop=0)


@dataclasses.dataclass(frozen=True)
class Outputs:
  """The files a render wrote.

  Attributes:
    png: the picture of the first frame with the minimap.
    video: the rollout.
  """

  png: str
  video: str


@dataclasses.dataclass(frozen=True)
class Setup:
  """What a render runs: its resolved config, the env, the agent.

  Attributes:
    cfg: the config with `body`, `out` and `fps` set.
    sim: the env and its compiled step.
    policy: the agent acting.
    hierarchical: whether `policy`'s carry holds an HL subgoal to draw.
    agent: how the figure's title names the agent.
  """

  cfg: RenderConfig
  sim: Sim
  policy: Controller
  hierarchical: bool
  agent: str


def render(setup: Setup, view: View) -> Outputs:
  """Rolls the agent out, writing the first frame's PNG and the video into `setup.cfg.out`;
  `view` draws `setup.sim.env`."""
  cfg, sim = setup.cfg, setup.sim
  os.makedirs(cfg.out, exist_ok=True)
  outputs = Outputs(png=os.path.join(cfg.out, "layout.png"),
                    video=os.path.join(cfg.out, f"rollout.{video_format(cfg.format)}"))
  frames = play(sim, setup.policy, jax.random.PRNGKey(cfg.seed), cfg.steps, setup.hierarchical)
  with _ffmpeg_subprocess(), open_video(outputs.video, cfg.fps) as writer:
    for t, (state, subgoal) in enumerate(frames):
      image = view.image(state, subgoal)
      if t == 0:
        rays = np.asarray(state.obs.rays, np.float64)
        title = (f"{cfg.body}, {setup.agent}: held-out layout {int(state.info.layout)}, "
                 f"seed {cfg.seed}" + ("" if subgoal is None else
                                       f", subgoal {subgoal} ({45 * subgoal} deg)"))
        save_png(outputs.png, image, state, ray_segments(view.data, view.site_ids, rays),
                 subgoal, sim.env.cfg, title)
      writer.append_data(with_minimap_inset(image, np.asarray(state.obs.minimap)))
  return outputs


def _resolve(cfg: RenderConfig, body: str, sim: Sim) -> RenderConfig:
  out = cfg.out or (os.path.join(cfg.run, "render") if cfg.run else
                    os.path.join("runs", f"render-{body}"))
  fps = cfg.fps or max(1, round(1.0 / sim.env.cfg.control_dt))
  m = sim.env.mj_model
  buffer = (m.vis.global_.offwidth, m.vis.global_.offheight)
  if cfg.width > buffer[0] or cfg.height > buffer[1]:
    raise ValueError(f"{cfg.width}x{cfg.height} exceeds the model's offscreen buffer of "
                     f"{buffer[0]}x{buffer[1]} pixels")
  return dataclasses.replace(cfg, body=body, out=out, fps=fps)


def make_setup(cfg: RenderConfig) -> Setup:
  """Loads the run's agent (or makes the random one) and its env; `cfg` validated.

  Raises:
    ValueError: on a body other than the run's, a frame larger than the offscreen buffer, or
      a run that cannot be loaded.
  """
  if cfg.run is None:
    body = cfg.body or "ball"
    sim = simulator(body, make_config(cfg.arena or "full"))
    return Setup(_resolve(cfg, body, sim), sim, RandomPolicy(sim.env.action_size), False,
                 "random actions")
  try:
    policy = hrljax.load_policy(cfg.run, member=cfg.member)
  except (UserError, OSError, ValueError) as e:
    raise ValueError(f"cannot load the agent of run {cfg.run!r}: {_first_line(e)}") from e
  tcfg = policy.config
  if cfg.body is not None and cfg.body != tcfg.body:
    raise ValueError(f"body {cfg.body!r} is not the run's body {tcfg.body!r}")
  env_cfg = (tcfg.env if cfg.arena is None else
             dataclasses.replace(tcfg.env, arena=ARENAS[cfg.arena]))
  sim = simulator(tcfg.body, env_cfg)
  which = "" if tcfg.population_size == 1 else f" (member {cfg.member}, seed {policy.seed})"
  return Setup(_resolve(cfg, tcfg.body, sim), sim, policy, tcfg.hierarchical,
               f"{tcfg.agent} agent of {cfg.run}{which}")


def _first_line(e: Exception) -> str:
  return (str(e).strip().splitlines() or [type(e).__name__])[0]


def main(argv: list[str] | None = None) -> int:
  """Parses flags, renders, prints the written paths; returns the exit status (2 on bad
  input, 1 when no OpenGL context can be made)."""
  try:
    cfg = parse_flags(lambda: tyro.cli(RenderConfig, args=argv, description=(
        "A picture (3D view with rays and subgoal, minimap) and a video of a walker in the "
        "walls corridor, acting randomly or as the agent of a training run.")))
  except UserError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  cache.enable()
  try:
    cfg.validate()
    setup = make_setup(cfg)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  try:
    view = View(setup.sim.env, cfg.width, cfg.height, cfg.camera)
  except (ImportError, AttributeError, RuntimeError, mujoco.FatalError) as e:
    print(f"error: no OpenGL context with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} "
          f"({_first_line(e)}); headless Linux needs MUJOCO_GL=egl (apt: libegl1 "
          "libopengl0 libgl1-mesa-dri) or MUJOCO_GL=osmesa (apt: libosmesa6)", file=sys.stderr)
    return 1
  print(f"[render] {setup.cfg.body}, {setup.agent}: compiling the env step, then "
        f"{cfg.steps} frames of {cfg.width}x{cfg.height}", file=sys.stderr, flush=True)
  try:
    outputs = render(setup, view)
  finally:
    view.close()
  print(outputs.png)
  print(outputs.video)
  return 0


if __name__ == "__main__":
  sys.exit(main())
