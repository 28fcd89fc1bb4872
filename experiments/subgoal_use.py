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
import numpy as np

from experiments.paths import Step, player
from hrljax.hrl.config import N_SUBGOALS
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.policy import Policy, load_policy


def play_first_episodes(policy: Policy, envs: int, seed: int = 0) -> Step:
  """(time_limit, envs) steps of the first episode of `envs` held-out layouts, played as
  `experiments.paths` plays them (`Policy.act`, greedy)."""
  keys = jax.random.split(jax.random.PRNGKey(seed), envs)
  trace = player(policy.config, policy.action_size).run(policy.hl_params, policy.ll_params, keys)
  return jax.tree.map(np.asarray, trace.steps)


def blocks(trace: Step, stall_m: float = 0.1) -> list[dict]:
  """The k-step blocks of the played episodes (`Step` stacked time-major, (T, E, ...)):
  subgoal, start, displacement along the subgoal and in x, and whether the walker stalled in
  it."""
  out = []
  envs = trace.subgoal.shape[1]
  for e in range(envs):
    alive = trace.alive[:, e]
    end = int(alive.sum())
    starts = [t for t in range(end) if trace.new_block[t, e]]
    # A step's position is the one before it, so the last block ends at the position before
    # the episode's last step.
    for t0, t1 in zip(starts, starts[1:] + [end - 1]):
      p0, p1 = trace.pos[t0, e], trace.pos[t1, e]
      g = int(trace.subgoal[t0, e])
      delta = p1 - p0
      out.append({"env": e, "subgoal": g, "x0": float(p0[0]), "y0": float(p0[1]),
                  "along": float(delta @ np.asarray(SUBGOAL_DIRECTIONS[g])),
                  "dx": float(delta[0]),
                  "stalled": bool(np.linalg.norm(delta) < stall_m)})
  return out


def summarize(run_dir: str, trace: Step, rows: list[dict]) -> dict:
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
