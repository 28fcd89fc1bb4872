"""Top-down pictures of whole held-out episodes of a run's agent, one panel per episode.

    python -m experiments.paths RUN_DIR [--member I | --all-members] [--episodes 4] [--seed 0]
        [--layouts eval|fresh|train] [--out PNG]

The agent of member `I` (default 0; `--all-members`: every member, one row of panels each),
greedy at both levels, plays `--episodes` whole episodes on the layouts of a pool (`--layouts`:
the held-out 'eval' pool the run's curves report, by default; 'fresh', layouts no run trains or
evaluates on, `hrljax.envs.arena.SPLITS`; or 'train'), from the first reset keys of `--seed`
that draw distinct layouts (while the pool has enough): every member plays the same layouts
from the same start poses. A panel shows the corridor from above
(floor, side and end walls, the layout's jutting walls, the goal line), the walker's path
coloured by step and, for a hierarchical agent, an arrow in the subgoal's direction at every HL
block start (every `k` steps): whether the HL navigates around the walls or just says "east".
Printed per episode: success, return, steps and the histogram of the subgoals chosen (0 =
east, counter-clockwise by 45 degrees).

Writes RUN_DIR/paths.png (for a population without `--all-members`: paths-member<I>.png)
unless `--out` names another file.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from hrljax.envs import make_env
from hrljax.envs.arena import SPLITS, Layout, wall_rects
from hrljax.envs.config import ArenaConfig
from hrljax.envs.corridor import CorridorEnv
from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import N_SUBGOALS, TrainConfig
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.policy import Policy, load_policy
from hrljax.run import cache
from hrljax.run.errors import UserError, cli

ARROW_RGB = (0.85, 0.1, 0.85)
"""Colour of the subgoal arrows (the rendered arrow's, `hrljax.render.SUBGOAL_RGBA`)."""
ARROW_M = 0.9
"""Length of a subgoal arrow, metres."""
WALL_RGB, FLOOR_RGB, GOAL_RGB = (0.25, 0.25, 0.3), (0.94, 0.94, 0.92), (0.1, 0.6, 0.2)
PATH_CMAP = "viridis"
"""Colours of the path by step, from 0 to the longest episode's end (no magenta in it)."""
CANDIDATE_KEYS = 8
"""Reset keys tried per episode in search of distinct layouts."""
POOL_NAMES = {"eval": "held-out layouts", "fresh": "fresh layouts (never trained or evaluated on)",
              "train": "training layouts"}
"""How a figure's title names each pool of `SPLITS`."""


@struct.dataclass
class Step:
  """One env step of every episode, (E, ...); stacked time-major, (T, E, ...).

  Attributes:
    pos: (E, 2) torso xy before the step, metres.
    subgoal: (E,) int32 the subgoal the step acted under (0 for flat agents).
    new_block: (E,) bool, the HL chose that subgoal at this step.
    alive: (E,) bool, the step belongs to the episode (it had not ended before it).
    reward: (E,) task reward of the step.
    success: (E,) bool, the step ended the episode at the goal.
  """

  pos: jax.Array
  subgoal: jax.Array
  new_block: jax.Array
  alive: jax.Array
  reward: jax.Array
  success: jax.Array


@struct.dataclass
class Trace:
  """E episodes played from their resets for the time limit T.

  Attributes:
    steps: (T, E, ...) every step; those past an episode's end are not `alive`.
    layout: (E,) int32 each episode's layout in the held-out pool.
    end_pos: (E, 2) torso xy after each episode's last step, metres.
  """

  steps: Step
  layout: jax.Array
  end_pos: jax.Array


@dataclasses.dataclass(frozen=True)
class Player:
  """The env of a run's config on one layout pool, and its two jitted functions.

  Attributes:
    env: the env on the pool's layouts.
    run: `(hl, ll, keys) -> Trace`, one greedy episode from each reset key of `keys` (E,).
    layouts: `keys -> (E,) int32`, the layout each reset key draws.
  """

  env: CorridorEnv
  run: Callable[..., Trace]
  layouts: Callable[[jax.Array], jax.Array]


@functools.lru_cache(maxsize=4)
def player(cfg: TrainConfig, action_size: int, layouts: str = "eval") -> Player:
  """The `Player` of a run's config and body's action size on the pool `layouts` (one of
  `SPLITS`); cached, so members, calls and tests in one process compile it once."""
  env = make_env(cfg.body, layouts=layouts, config=cfg.env)

  def run(hl: LevelParams | None, ll: LevelParams, keys: jax.Array) -> Trace:
    # The loaded policy's parameters as arguments, not constants (`act` reads no `update`).
    policy = Policy(config=cfg, hl_params=hl, ll_params=ll, update=-1, action_size=action_size)
    act = jax.vmap(policy.act)

    def one_step(carry, t):
      state, pcarry, alive, end_pos = carry
      step_keys = jax.vmap(lambda key: jax.random.fold_in(key, t))(keys)
      action, pnext = act(state.obs, step_keys, pcarry)
      nxt = jax.vmap(env.advance)(state, action)  # no auto-reset: steps past the end are masked
      step = Step(pos=state.obs.pos, subgoal=pnext.subgoal, new_block=pcarry.starts_block,
                  alive=alive, reward=nxt.reward, success=alive & nxt.info.success)
      end_pos = jnp.where(alive[:, None], nxt.obs.pos, end_pos)
      return (nxt, pnext, alive & ~nxt.done, end_pos), step

    start = jax.vmap(env.reset)(keys)
    pcarry = jax.vmap(lambda _: policy.initial_carry())(keys)
    alive = jnp.ones(keys.shape[0], bool)
    (_, _, _, end_pos), steps = jax.lax.scan(one_step, (start, pcarry, alive, start.obs.pos),
                                             jnp.arange(cfg.env.time_limit))
    return Trace(steps=steps, layout=start.info.layout, end_pos=end_pos)

  # Only the layout draw of reset survives compilation: the rest of the reset is dead code.
  layouts = jax.vmap(lambda key: env.reset(key).info.layout)
  return Player(env=env, run=jax.jit(run), layouts=jax.jit(layouts))


@dataclasses.dataclass(frozen=True)
class Episode:
  """One played episode, as drawn.

  Attributes:
    path: (steps + 1, 2) torso xy from the start to the end of the episode, metres.
    block_starts: (blocks, 2) torso xy where each HL block started (empty for flat agents).
    subgoals: (blocks,) int the subgoal chosen at each block start.
    walls: (n_walls, 4) the layout's jutting walls inside the corridor, rows [x0, x1, y0, y1].
    layout: the layout's index in its pool.
    success: the walker crossed the goal line.
    episode_return: the task return, summed over the episode's steps.
  """

  path: np.ndarray
  block_starts: np.ndarray
  subgoals: np.ndarray
  walls: np.ndarray
  layout: int
  success: bool
  episode_return: float

  @property
  def steps(self) -> int:
    """Env steps the episode took."""
    return len(self.path) - 1

  @property
  def subgoal_counts(self) -> np.ndarray:
    """(N_SUBGOALS,) blocks that chose each subgoal."""
    return np.bincount(self.subgoals, minlength=N_SUBGOALS)


def episodes(trace: Trace, pool: Layout, arena: ArenaConfig,
             hierarchical: bool) -> list[Episode]:
  """The E episodes of `trace` (numpy) on the layouts of `pool` (the pool it played)."""
  out = []
  for e in range(trace.layout.shape[0]):
    s = jax.tree.map(lambda x: x[:, e], trace.steps)
    n = int(s.alive.sum())  # alive is a prefix: an episode ends once
    blocks = s.new_block[:n] & hierarchical
    layout = int(trace.layout[e])
    walls = np.asarray(wall_rects(jax.tree.map(lambda x: x[layout], pool), arena))
    out.append(Episode(
        path=np.concatenate([s.pos[:n], trace.end_pos[None, e]]),
        block_starts=s.pos[:n][blocks], subgoals=s.subgoal[:n][blocks], walls=walls,
        layout=layout, success=bool(s.success.any()),
        episode_return=float(s.reward[:n].sum())))
  return out


def reset_keys(policy: Policy, seed: int, n: int, layouts: str = "eval") -> jax.Array:
  """(n,) reset keys, split from `seed`, whose episodes start on distinct layouts of the pool
  `layouts`; layouts repeat only once every layout is used or more keys would be needed."""
  candidates = jax.random.split(jax.random.PRNGKey(seed), CANDIDATE_KEYS * n)
  drawn = np.asarray(player(policy.config, policy.action_size, layouts).layouts(candidates))
  _, first = np.unique(drawn, return_index=True)
  first = np.sort(first)
  rest = np.setdiff1d(np.arange(len(drawn)), first)
  return candidates[np.concatenate([first, rest])[:n]]


def play(policy: Policy, keys: jax.Array, layouts: str = "eval") -> list[Episode]:
  """Greedy episodes of `policy` on the pool `layouts` (one of `SPLITS`), one from each reset
  key of `keys` (E,)."""
  cfg = policy.config
  p = player(cfg, policy.action_size, layouts)
  trace = jax.tree.map(np.asarray, p.run(policy.hl_params, policy.ll_params, keys))
  return episodes(trace, p.env.pool, cfg.env.arena, cfg.hierarchical)


def _draw_arena(ax, arena: ArenaConfig, walls: np.ndarray) -> None:
  half, t = arena.width / 2.0, arena.wall_thickness
  x0, x1 = arena.back_wall_x, arena.course_length
  ax.add_patch(Rectangle((x0, -half), x1 - x0, 2 * half, color=FLOOR_RGB, zorder=0))
  for y in (half, -half - t):  # the side walls, drawn as thin as a jutting wall
    ax.add_patch(Rectangle((x0 - t, y), x1 - x0 + 2 * t, t, color=WALL_RGB, zorder=1))
  for x in (x0 - t, x1):  # the back and end walls
    ax.add_patch(Rectangle((x, -half), t, 2 * half, color=WALL_RGB, zorder=1))
  for wx0, wx1, wy0, wy1 in walls:
    ax.add_patch(Rectangle((wx0, wy0), wx1 - wx0, wy1 - wy0, color=WALL_RGB, zorder=1))
  ax.axvline(arena.goal_x, color=GOAL_RGB, linestyle="--", linewidth=1.5, zorder=1)
  ax.set(xlim=(x0 - t - 0.3, x1 + t + 0.3), ylim=(-half - t - 0.3, half + t + 0.3))
  ax.set_aspect("equal")


def draw_episode(ax, episode: Episode, arena: ArenaConfig, max_steps: int,
                 title: str) -> LineCollection:
  """Draws `episode` on the axes `ax`: the arena, the path (a LineCollection coloured by step
  from 0 to `max_steps`, returned) and a subgoal arrow (one quiver) at each block start."""
  _draw_arena(ax, arena, episode.walls)
  p = episode.path
  line = LineCollection(np.stack([p[:-1], p[1:]], axis=1), cmap=PATH_CMAP, linewidths=2.0,
                        zorder=3)
  line.set_array(np.arange(episode.steps))
  line.set_clim(0, max_steps)
  ax.add_collection(line)
  ax.plot(*p[0], "o", color="black", markersize=4, zorder=4)
  if len(episode.subgoals):
    uv = ARROW_M * SUBGOAL_DIRECTIONS[episode.subgoals]
    ax.quiver(episode.block_starts[:, 0], episode.block_starts[:, 1], uv[:, 0], uv[:, 1],
              color=ARROW_RGB, angles="xy", scale_units="xy", scale=1.0, units="dots",
              width=2.5, headwidth=3.5, headlength=4.0, headaxislength=3.5, zorder=5)
  ax.set_title(title, fontsize=9)
  ax.tick_params(labelsize=7)
  return line


def panel_title(label: str, ep: Episode) -> str:
  """A panel's title: the row's label, the layout, success, return and steps."""
  return (f"{label}, layout {ep.layout}: {'success' if ep.success else 'no success'}, "
          f"return {ep.episode_return:.2f}, {ep.steps} steps")


def figure(rows: list[tuple[str, list[Episode]]], arena: ArenaConfig, title: str,
           caption: Callable[[str, Episode], str] = panel_title) -> Figure:
  """One row of panels per (label, episodes) of `rows`, a panel per episode, titled by
  `caption(label, episode)`; one colour scale of steps for all."""
  n_rows, n_cols = len(rows), max(len(eps) for _, eps in rows)
  max_steps = max(ep.steps for _, eps in rows for ep in eps)
  length = arena.course_length - arena.back_wall_x + 2 * arena.wall_thickness + 0.6
  width = arena.width + 2 * arena.wall_thickness + 0.6
  panel_w = float(np.clip(0.3 * length, 5.0, 12.0))
  panel_h = panel_w * width / length + 0.7
  fig = Figure(figsize=(n_cols * panel_w + 1.0, n_rows * panel_h + 0.6), dpi=100,
               layout="constrained")
  axes = fig.subplots(n_rows, n_cols, squeeze=False)
  line = None
  for r, (label, eps) in enumerate(rows):
    for c in range(n_cols):
      ax = axes[r, c]
      if c >= len(eps):
        ax.set_axis_off()
        continue
      ep = eps[c]
      line = draw_episode(ax, ep, arena, max_steps, caption(label, ep))
  fig.colorbar(line, ax=axes, label="step", fraction=0.02, pad=0.01)
  fig.suptitle(title, fontsize=10)
  return fig


def save(fig: Figure, path: str) -> None:
  """Writes `fig` to `path` as PNG atomically (a temporary file, then `os.replace`)."""
  tmp = f"{path}.tmp-{os.getpid()}.png"
  try:
    fig.savefig(tmp, format="png")
    os.replace(tmp, path)
  finally:
    if os.path.exists(tmp):
      os.remove(tmp)


def default_out(run_dir: str, member: int | None, population_size: int) -> str:
  """RUN_DIR/paths.png, or paths-member<i>.png for one member `member` of a population."""
  name = "paths.png" if member is None or population_size == 1 else f"paths-member{member}.png"
  return os.path.join(run_dir, name)


def describe(label: str, e: int, ep: Episode, hierarchical: bool) -> str:
  """One printed line of an episode."""
  subgoals = (f"subgoals (0=E ... 7=SE) {' '.join(map(str, ep.subgoal_counts))}" if hierarchical
              else "no subgoals (flat agent)")
  return (f"{label} episode {e} (layout {ep.layout}): success {'yes' if ep.success else 'no'},"
          f" return {ep.episode_return:.3f}, {ep.steps} steps, {subgoals}")


def add_run_arguments(p: argparse.ArgumentParser) -> None:
  """The arguments this module and `experiments.hl_follow` share: RUN_DIR, `--member I` or
  `--all-members`, and `--layouts` (checked by `check_layouts`)."""
  p.add_argument("run_dir")
  which = p.add_mutually_exclusive_group()
  which.add_argument("--member", type=int, default=None, help="population member (default 0)")
  which.add_argument("--all-members", action="store_true", help="one row of panels per member")
  p.add_argument("--layouts", default="eval",
                 help=f"the layout pool, one of {', '.join(SPLITS)} (default eval: held out)")


def check_layouts(layouts: str) -> None:
  """A one-line error unless `layouts` names a pool of `SPLITS`."""
  if layouts not in SPLITS:
    raise UserError(f"unknown layout pool {layouts!r}; valid pools: {', '.join(SPLITS)}")


def _parse(argv: list[str]) -> argparse.Namespace:
  p = argparse.ArgumentParser(prog="python -m experiments.paths",
                              description=__doc__.splitlines()[0])
  add_run_arguments(p)
  p.add_argument("--episodes", type=int, default=4)
  p.add_argument("--seed", type=int, default=0, help="seeds the episodes' reset keys")
  p.add_argument("--out", default=None, help="PNG to write (default: in RUN_DIR)")
  args = p.parse_args(argv)
  if args.episodes < 1:
    raise UserError(f"--episodes must be at least 1, got {args.episodes}")
  check_layouts(args.layouts)
  return args


def main(argv: list[str]) -> int:
  args = _parse(argv)
  cache.enable()
  first = load_policy(args.run_dir, member=args.member or 0)
  cfg = first.config
  members = range(cfg.population_size) if args.all_members else [first.member]
  keys = reset_keys(first, args.seed, args.episodes, args.layouts)
  rows = []
  for m in members:
    policy = first if m == first.member else load_policy(args.run_dir, member=m)
    label = f"member {m} (seed {policy.seed})"
    eps = play(policy, keys, args.layouts)
    for e, ep in enumerate(eps):
      print(describe(label, e, ep, cfg.hierarchical))
    rows.append((label, eps))
  arrows = (f"arrows: the HL's subgoal at each block start (every {cfg.k} steps)"
            if cfg.hierarchical else "flat agent: no subgoals")
  fig = figure(rows, cfg.env.arena, (
      f"{cfg.agent} agent, {cfg.body}: {args.run_dir} (update {first.update}); greedy episodes "
      f"on {POOL_NAMES[args.layouts]}, reset seed {args.seed}; path coloured by step, {arrows}"))
  out = args.out or default_out(args.run_dir, None if args.all_members else first.member,
                                cfg.population_size)
  save(fig, out)
  print(out)
  return 0


if __name__ == "__main__":
  sys.exit(cli(main))
