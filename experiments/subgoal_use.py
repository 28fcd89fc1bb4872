"""What a run's HL asks for and what its LL does with it, on held-out layouts.

    python -m experiments.subgoal_use RUN_DIR [RUN_DIR ...] [--envs 16] [--out FILE.json]

For each run: its newest checkpoint's agent, greedy at both levels as in evaluation, plays the
first episode of `--envs` held-out layouts. Every k-step block (one HL choice) is recorded: the
subgoal, where the block started and ended, and so how far the walker moved along the subgoal
(what the LL's guiding reward pays) and in x (what the task pays). A block is *stalled* when the
walker moved less than `--stall-m` (0.1 m) in it. Printed per run: success, the x reached, the
share of blocks that went to each subgoal (0 = +x, counter-clockwise, 45 degrees apart), the
mean displacement along the subgoal and in x, and the subgoals of the stalled blocks.

A diagnostic for transfers whose frozen HL gives no success (README, Transfer): whether the
HL keeps asking for directions the new LL doesn't follow, and where.
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hrljax.envs import make_env
from hrljax.envs.corridor import State
from hrljax.hrl.config import N_SUBGOALS
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.policy import Policy, load_policy


@struct.dataclass
class Trace:
  """One env step of a played episode.

  Attributes:
    pos: (2,) torso xy before the step.
    subgoal: () int32 the subgoal the step acted under.
    new_block: () bool, the HL chose that subgoal at this step.
    alive: () bool, the step belongs to the first episode.
    success: () bool, the step ended that episode at the goal.
  """

  pos: jax.Array
  subgoal: jax.Array
  new_block: jax.Array
  alive: jax.Array
  success: jax.Array


def play_first_episodes(policy: Policy, envs: int, seed: int = 0) -> Trace:
  """(time_limit, envs) traces of the first episode of `envs` held-out layouts."""
  cfg = policy.config
  env = make_env(cfg.body, layouts="eval", config=cfg.env)
  keys = jax.random.split(jax.random.PRNGKey(seed), envs)

  def one_step(carry, t):
    state, pcarry, alive = carry
    new_block = pcarry.step_in_block == 0
    step_keys = jax.vmap(lambda k: jax.random.fold_in(k, t))(keys)
    action, pnext = jax.vmap(policy.act)(state.obs, step_keys, pcarry)
    nxt = jax.vmap(env.step)(state, action)
    trace = Trace(pos=state.obs.pos, subgoal=pnext.subgoal, new_block=new_block, alive=alive,
                  success=alive & nxt.info.success)
    return (nxt, pnext, alive & ~nxt.done), trace

  @jax.jit
  def run():
    state: State = jax.vmap(env.reset)(keys)
    pcarry = jax.vmap(lambda _: policy.initial_carry())(keys)
    alive = jnp.ones(envs, bool)
    _, traces = jax.lax.scan(one_step, (state, pcarry, alive), jnp.arange(cfg.env.time_limit))
    return traces

  return jax.tree.map(np.asarray, run())


def blocks(trace: Trace, stall_m: float = 0.1) -> list[dict]:
  """The k-step blocks of the played episodes: subgoal, start, displacement along the subgoal
  and in x, and whether the walker stalled in it."""
  out = []
  envs = trace.subgoal.shape[1]
  for e in range(envs):
    alive = trace.alive[:, e]
    end = int(alive.sum())
    starts = [t for t in range(end) if trace.new_block[t, e]]
    # The state after an episode's last step is the next episode's start (auto-reset), so the
    # last block ends at the position before its last step.
    for t0, t1 in zip(starts, starts[1:] + [end - 1]):
      p0, p1 = trace.pos[t0, e], trace.pos[t1, e]
      g = int(trace.subgoal[t0, e])
      delta = p1 - p0
      out.append({"env": e, "subgoal": g, "x0": float(p0[0]), "y0": float(p0[1]),
                  "along": float(delta @ np.asarray(SUBGOAL_DIRECTIONS[g])),
                  "dx": float(delta[0]),
                  "stalled": bool(np.linalg.norm(delta) < stall_m)})
  return out


def summarize(run_dir: str, trace: Trace, rows: list[dict]) -> dict:
  """The run's shares, means and stalls over `rows` (see the module docstring)."""
  subgoals = np.array([r["subgoal"] for r in rows])
  stalled = np.array([r["stalled"] for r in rows])
  envs = trace.subgoal.shape[1]
  x_end = [max(r["x0"] for r in rows if r["env"] == e) for e in range(envs)]
  share = lambda mask: [float(np.mean(subgoals[mask] == g)) if mask.any() else 0.0
                        for g in range(N_SUBGOALS)]
  return {
      "run": run_dir,
      "success": float(trace.success.any(0).mean()),
      "blocks": len(rows),
      "median_x_reached": float(np.median(x_end)),
      "subgoal_share": share(np.ones(len(rows), bool)),
      "mean_along_m": float(np.mean([r["along"] for r in rows])),
      "mean_dx_m": float(np.mean([r["dx"] for r in rows])),
      "stalled_share": float(stalled.mean()),
      "stalled_subgoal_share": share(stalled),
  }


def _print(s: dict) -> None:
  pct = lambda xs: " ".join(f"{100 * x:3.0f}" for x in xs)
  print(f"{s['run']}: success {100 * s['success']:.0f}%, median x reached "
        f"{s['median_x_reached']:.1f} m, {s['blocks']} blocks")
  print(f"  subgoal share %  (0=+x ... 7)  {pct(s['subgoal_share'])}")
  print(f"  per block: {s['mean_along_m']:.3f} m along the subgoal, {s['mean_dx_m']:.3f} m in x;"
        f" stalled {100 * s['stalled_share']:.0f}% of blocks")
  print(f"  stalled blocks' subgoals %     {pct(s['stalled_subgoal_share'])}")


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("run_dirs", nargs="+")
  p.add_argument("--envs", type=int, default=16)
  p.add_argument("--stall-m", type=float, default=0.1)
  p.add_argument("--out", default=None)
  args = p.parse_args(argv)
  results = []
  for run_dir in args.run_dirs:
    policy = load_policy(run_dir)
    if policy.hl_params is None:
      print(f"error: {run_dir} is a flat agent: it has no HL", file=sys.stderr)
      return 2
    trace = play_first_episodes(policy, args.envs)
    rows = blocks(trace, args.stall_m)
    results.append(summarize(run_dir, trace, rows) | {"update": policy.update})
    _print(results[-1])
  if args.out:
    with open(args.out, "w") as f:
      json.dump(results, f, indent=1)
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
