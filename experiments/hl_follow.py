"""Does a run's HL navigate by itself? Its greedy subgoals steer an ideal follower.

    python -m experiments.hl_follow RUN_DIR [--member I | --all-members] [--layouts eval]
        [--speed 2.0] [--radius 0.3] [--out FILE.json] [--png FILE.png [--draw 3]]

A frozen HL hands a new body its subgoals and nothing else; whether they lead through the
gaps is a property of the HL alone, yet a transfer run mixes it with how well the new LL
learns. Here the LL is replaced by a follower that does exactly what it is asked: a disc of
`--radius` metres (the ball's, 0.3 m, by default) that moves `--speed` m/s along the current
subgoal, one control step (`env.control_dt`) at a time, sliding along a wall it would enter
(the x or the y part of the move alone, the full move first) and facing its subgoal (the
heading the HL sees). Every `k` steps the member's HL, greedy, picks the subgoal from the
minimap and pose the env would show it at that point. Each layout of the pool (`--layouts`:
the held-out 'eval' pool by default, or 'fresh' or 'train') is played once from x = y = 0
for the env's time limit; the follower succeeds when it crosses the goal line.

Printed and written (`--out`, default RUN_DIR/hl-follow.json) per member: the share of layouts
solved, the mean furthest x, the median steps to the goal of the solved ones, the share of
blocks whose subgoal is the scripted HL's (`hrljax.hrl.scripted`, the rule agreement of the
run's evaluations, here along the follower's path) and the subgoal histogram; and the same for
the scripted rule itself under the same follower, the reference (it solves every layout of both
arenas' held-out pools at 0.5 s blocks: `tests/hrl/test_scripted.py`). `--png` draws the
follower's episodes on the first `--draw` layouts of the pool, a row for the rule and one per
member, with `experiments.paths`' panels (the path coloured by step, an arrow at every block
start: where the HL alone leads).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from experiments import paths
from hrljax.envs import arena as arena_lib
from hrljax.envs import minimap as mm
from hrljax.envs.config import EnvConfig
from hrljax.envs.corridor import Obs
from hrljax.hrl import scripted
from hrljax.hrl.acting import make_actor
from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import N_SUBGOALS, TrainConfig
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.policy import load_policy
from hrljax.run import cache, configio
from hrljax.run.errors import UserError, cli

BALL_RADIUS_M = 0.3
"""The ball's radius (`hrljax.envs.walkers.ball`), the follower's by default."""
BALL_SPEED_MPS = 2.0
"""About the learned ball's pace on the full arena: 48 m in 490-500 steps of 0.05 s."""
SLIDES = jnp.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]], jnp.float32)
"""The moves a blocked follower tries, in order: the whole move, its x part, its y part."""

Decide = Callable[[object, jax.Array, jax.Array, jax.Array], jax.Array]
"""`(params, minimap (H, W), pos (2,), heading ()) -> () int32 subgoal` for one env; `params`
is passed through (the HL's, or None for the rule), so one compile serves every member."""


@struct.dataclass
class Path:
  """The follower's episodes on a pool of L layouts over T steps.

  Attributes:
    pos: (L, T + 1, 2) position before each step and after the last, metres.
    subgoal: (L, T) int32 the subgoal each step moved along.
    rule: (L, T) int32 the scripted HL's subgoal at each step's position.
    new_block: (L, T) bool, the HL chose at this step (and the episode was still on).
    done_at: (L,) int32 the step that crossed the goal line, or T when none did.
  """

  pos: jax.Array
  subgoal: jax.Array
  rule: jax.Array
  new_block: jax.Array
  done_at: jax.Array


def blocked(pos: jax.Array, rects: jax.Array, radius: float, half_width: float) -> jax.Array:
  """Whether a disc of `radius` at `pos` (..., 2) overlaps one of the walls `rects` (n, 4),
  rows [x0, x1, y0, y1], or crosses a side wall at |y| = `half_width`: (...,) bool."""
  near_x = jnp.clip(pos[..., None, 0], rects[:, 0], rects[:, 1])
  near_y = jnp.clip(pos[..., None, 1], rects[:, 2], rects[:, 3])
  into_wall = jnp.any(jnp.hypot(pos[..., None, 0] - near_x, pos[..., None, 1] - near_y)
                      < radius, axis=-1)
  return into_wall | (jnp.abs(pos[..., 1]) > half_width - radius)


def follow(decide: Decide, params, layout: arena_lib.Layout, env: EnvConfig, k: int,
           speed: float, radius: float) -> Path:
  """One layout's episode of the follower under `decide`, for `env.time_limit` steps (vmap it
  over a pool).

  Args:
    decide: the HL's decision for one env (`Decide`).
    params: what `decide` takes first (a member's HL `LevelParams`, or None for the rule).
    layout: one layout (unbatched `Layout`).
    env: the env config whose arena, minimap, control step and time limit apply.
    k: steps per HL decision.
    speed: the follower's speed, m/s.
    radius: the follower's radius, m.

  Returns:
    The episode as a `Path` without its leading layout axis: pos (T + 1, 2), subgoal,
    rule and new_block (T,), done_at ().
  """
  a = env.arena
  cmap = mm.course_map(layout, env)
  rects = arena_lib.wall_rects(layout, a)
  step_m = speed * env.control_dt

  def one_step(carry, t):
    pos, heading, subgoal, done = carry
    window = mm.minimap(cmap, pos, env)
    starts = t % k == 0
    subgoal = jnp.where(starts, decide(params, window, pos, heading), subgoal).astype(jnp.int32)
    direction = jnp.asarray(SUBGOAL_DIRECTIONS, jnp.float32)[subgoal]
    heading = jnp.where(starts, jnp.arctan2(direction[1], direction[0]), heading)
    candidates = pos + step_m * direction * SLIDES
    free = ~blocked(candidates, rects, radius, a.width / 2.0)
    moved = jnp.where(free.any(), candidates[jnp.argmax(free)], pos)
    nxt = jnp.where(done, pos, moved)
    record = (pos, subgoal, scripted.subgoal(window, pos, env), starts & ~done)
    return (nxt, heading, subgoal, done | (nxt[0] >= a.goal_x)), record

  start = (jnp.zeros(2, jnp.float32), jnp.zeros(()), jnp.zeros((), jnp.int32),
           jnp.zeros((), bool))
  (end, _, _, _), (pos, subgoal, rule, new_block) = jax.lax.scan(
      one_step, start, jnp.arange(env.time_limit))
  crossed = pos[1:, 0] >= a.goal_x
  done_at = jnp.where(crossed.any(), jnp.argmax(crossed), env.time_limit)
  return Path(pos=jnp.concatenate([pos, end[None]]), subgoal=subgoal, rule=rule,
              new_block=new_block, done_at=done_at.astype(jnp.int32))


@functools.lru_cache(maxsize=4)
def hl_decide(cfg: TrainConfig, action_size: int) -> Decide:
  """The greedy decision of a run's HL (the rule for `hrl-scripted`) from the HL's inputs alone,
  its parameters (`LevelParams` of one member) the first argument: the LL's parts of the
  observation are left empty (the HL does not read them). Cached, so members share a compile."""
  actor = make_actor(cfg, action_size)
  empty = jnp.zeros((1,), jnp.float32)

  def decide(hl: LevelParams, window, pos, heading):
    obs = Obs(rays=empty, proprio=empty, minimap=window, pos=pos, heading=heading)
    return actor.decide(hl, obs, jax.random.PRNGKey(0), deterministic=True).subgoal
  return decide


@functools.lru_cache(maxsize=4)
def rule_decide(env: EnvConfig) -> Decide:
  """The scripted HL's decision (its params unused)."""
  return lambda _, window, pos, heading: scripted.subgoal(window, pos, env)


@functools.partial(jax.jit, static_argnums=(0, 3, 4, 5, 6))
def _follow_pool(decide: Decide, params, pool: arena_lib.Layout, env: EnvConfig, k: int,
                 speed: float, radius: float) -> Path:
  return jax.vmap(lambda layout: follow(decide, params, layout, env, k, speed, radius))(pool)


def follow_pool(decide: Decide, params, pool: arena_lib.Layout, env: EnvConfig, k: int,
                speed: float, radius: float) -> Path:
  """`follow` with `params` on every layout of `pool`, as numpy arrays."""
  return jax.tree.map(np.asarray, _follow_pool(decide, params, pool, env, k, speed, radius))


def summary(path: Path, goal_x: float) -> dict:
  """The follower's figures over a pool.

  Args:
    path: `follow_pool`'s numpy `Path` over L layouts.
    goal_x: the goal line's x, m (the furthest x counts up to it).

  Returns:
    layouts (L), success (share solved), x_reached (mean furthest x), median_steps_to_goal
    (of the solved; None when none was), rule_agreement (share of blocks whose subgoal is the
    rule's; None without blocks) and subgoal_share (8 shares of the blocks, 0 = east,
    counter-clockwise).
  """
  solved = path.done_at < path.subgoal.shape[1]
  blocks = path.new_block
  chosen = path.subgoal[blocks]
  counts = np.bincount(chosen, minlength=N_SUBGOALS)
  return {
      "layouts": int(solved.size),
      "success": float(solved.mean()),
      "x_reached": float(np.minimum(path.pos[..., 0].max(axis=1), goal_x).mean()),
      "median_steps_to_goal": float(np.median(path.done_at[solved] + 1)) if solved.any() else None,
      "rule_agreement": float((chosen == path.rule[blocks]).mean()) if chosen.size else None,
      "subgoal_share": (counts / max(counts.sum(), 1)).round(4).tolist(),
  }


def episodes(path: Path, pool: arena_lib.Layout, env: EnvConfig, n: int) -> list[paths.Episode]:
  """The follower's episodes on the first `n` layouts of `pool`, as `experiments.paths` draws
  them (no return: the follower earns none)."""
  out = []
  for i in range(min(n, path.done_at.shape[0])):
    end = min(int(path.done_at[i]) + 1, path.subgoal.shape[1])
    blocks = path.new_block[i, :end]
    layout = jax.tree.map(lambda x: x[i], pool)
    out.append(paths.Episode(
        path=path.pos[i, :end + 1], block_starts=path.pos[i, :end][blocks],
        subgoals=path.subgoal[i, :end][blocks],
        walls=np.asarray(arena_lib.wall_rects(layout, env.arena)), layout=i,
        success=bool(path.done_at[i] < path.subgoal.shape[1]), episode_return=float("nan")))
  return out


def caption(label: str, ep: paths.Episode) -> str:
  """A follower panel's title: no return."""
  return (f"{label}, layout {ep.layout}: {'solved' if ep.success else 'not solved'}, "
          f"{ep.steps} steps")


def _parse(argv: list[str]) -> argparse.Namespace:
  p = argparse.ArgumentParser(prog="python -m experiments.hl_follow",
                              description=__doc__.splitlines()[0])
  paths.add_run_arguments(p)
  p.add_argument("--speed", type=float, default=BALL_SPEED_MPS, help="follower's m/s")
  p.add_argument("--radius", type=float, default=BALL_RADIUS_M, help="follower's metres")
  p.add_argument("--out", default=None, help="JSON to write (default RUN_DIR/hl-follow.json)")
  p.add_argument("--png", default=None, help="also draw the follower's episodes to this PNG")
  p.add_argument("--draw", type=int, default=3, help="layouts drawn per row with --png")
  args = p.parse_args(argv)
  if args.draw < 1:
    raise UserError(f"--draw must be at least 1, got {args.draw}")
  paths.check_layouts(args.layouts)
  if not args.speed > 0 or not args.radius > 0:
    raise UserError(f"--speed and --radius must be > 0, got {args.speed:g} and {args.radius:g}")
  return args


def _line(label: str, s: dict) -> str:
  steps = "-" if s["median_steps_to_goal"] is None else f"{s['median_steps_to_goal']:.0f}"
  agree = "-" if s["rule_agreement"] is None else f"{s['rule_agreement']:.2f}"
  top = np.argsort(s["subgoal_share"])[::-1][:3]
  names = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
  return (f"{label:<22} solved {s['success']:6.1%} of {s['layouts']}  x {s['x_reached']:5.1f} m  "
          f"median steps {steps:>5}  rule agreement {agree}  subgoals "
          + " ".join(f"{names[i]} {s['subgoal_share'][i]:.2f}" for i in top))


def main(argv: list[str]) -> int:
  args = _parse(argv)
  cache.enable()
  first = load_policy(args.run_dir, member=args.member or 0)
  cfg = first.config
  if not cfg.hierarchical:
    raise UserError(f"{args.run_dir} is a flat agent's run ({cfg.agent}): it has no HL to follow")
  members = range(cfg.population_size) if args.all_members else [first.member]
  env = cfg.env
  pool = arena_lib.make_layouts(env.arena, args.layouts)
  shape = (cfg.k, args.speed, args.radius)
  rule = follow_pool(rule_decide(env), None, pool, env, *shape)
  out = {"run": args.run_dir, "agent": cfg.agent, "layouts": args.layouts, "k": cfg.k,
         "speed_mps": args.speed, "radius_m": args.radius,
         "rule": summary(rule, env.arena.goal_x), "members": []}
  rows = [("scripted rule", episodes(rule, pool, env, args.draw))]
  print(_line("scripted rule", out["rule"]))
  for m in members:
    policy = first if m == first.member else load_policy(args.run_dir, member=m)
    followed = follow_pool(hl_decide(cfg, policy.action_size), policy.hl_params, pool, env,
                           *shape)
    s = summary(followed, env.arena.goal_x)
    out["members"].append({"member": m, "seed": policy.seed, **s})
    label = f"member {m} (seed {policy.seed})"
    rows.append((label, episodes(followed, pool, env, args.draw)))
    print(_line(label, s))
  if args.png:
    paths.save(paths.figure(rows, env.arena, (
        f"{cfg.agent} {cfg.body}'s HL alone: an ideal follower ({args.radius:g} m disc at "
        f"{args.speed:g} m/s) on {paths.POOL_NAMES[args.layouts]}, a subgoal every {cfg.k} steps"
        f" (arrows); {args.run_dir}"), caption), args.png)
    print(f"wrote {args.png}")
  path = args.out or os.path.join(args.run_dir, "hl-follow.json")
  configio.write_atomic(path, json.dumps(out, indent=2))
  print(f"wrote {path}")
  return 0


if __name__ == "__main__":
  sys.exit(cli(main, sys.argv[1:]))
