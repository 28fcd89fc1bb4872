"""Which level parks the ant short of the goal line: the HL's late subgoals, or the LL?

    python results/ant-source-via-ball-gpu-h200-2026-12-24/east_probe.py RUN_DIR
        [--members 0 1 3] [--episodes 128] [--from-x 45.0]

Plays each member's greedy agent on the held-out pool twice from the same reset keys: as
trained, and with every subgoal forced to east (0) once the torso is past `--from-x`. If the
forced runs cross the line where the trained ones park, the HL's late choices park them; if
they park as well, the LL does not cross under an east subgoal either. Prints, per member and
condition, success, the episodes that ended at the time limit within 2 m of the goal line
("parked"), and the mean x at the episode's end.
"""

from __future__ import annotations

import argparse
import functools

import jax
import jax.numpy as jnp
import numpy as np

from experiments.paths import reset_keys
from hrljax.envs import make_env
from hrljax.hrl.acting import make_actor
from hrljax.policy import load_policy


@functools.lru_cache(maxsize=4)
def runner(cfg, action_size: int, from_x: float | None):
  """`(hl, ll, keys) -> {success, timed_out, end_x}` (E,) of greedy episodes from `keys`,
  every subgoal forced east once the torso is past `from_x` (None: never); jitted once."""
  env = make_env(cfg.body, layouts="eval", config=cfg.env)
  actor = make_actor(cfg, action_size)

  def act(hl, ll, obs, clock_subgoal, step_in_block):
    chosen = actor.decide(hl, obs, jax.random.PRNGKey(0), True).subgoal
    subgoal = jnp.where(step_in_block == 0, chosen, clock_subgoal).astype(jnp.int32)
    if from_x is not None:
      subgoal = jnp.where(obs.pos[0] > from_x, 0, subgoal).astype(jnp.int32)
    return actor.ll_act(ll, obs, subgoal, jax.random.PRNGKey(0), True).action, subgoal

  @jax.jit
  def run(hl, ll, keys):
    def step(carry, t):
      state, subgoal, alive, success, timed_out, end_x = carry
      action, subgoal = jax.vmap(act, in_axes=(None, None, 0, 0, None))(
          hl, ll, state.obs, subgoal, t % cfg.k)
      nxt = jax.vmap(env.advance)(state, action)
      success = success | (alive & nxt.info.success)
      timed_out = timed_out | (alive & nxt.info.truncated)
      end_x = jnp.where(alive, nxt.obs.pos[:, 0], end_x)
      return (nxt, subgoal, alive & ~nxt.done, success, timed_out, end_x), None
    start = jax.vmap(env.reset)(keys)
    no = jnp.zeros(keys.shape[0], bool)
    init = (start, jnp.zeros(keys.shape[0], jnp.int32), ~no, no, no, start.obs.pos[:, 0])
    (*_, success, timed_out, end_x), _ = jax.lax.scan(step, init,
                                                      jnp.arange(cfg.env.time_limit))
    return {"success": success, "timed_out": timed_out, "end_x": end_x}

  return run


def main() -> None:
  p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
  p.add_argument("run_dir")
  p.add_argument("--members", type=int, nargs="+", default=[0, 1, 3])
  p.add_argument("--episodes", type=int, default=128)
  p.add_argument("--from-x", type=float, default=45.0)
  p.add_argument("--seed", type=int, default=0)
  args = p.parse_args()
  for m in args.members:
    policy = load_policy(args.run_dir, member=m)
    goal_x = policy.config.env.arena.goal_x
    keys = reset_keys(policy, args.seed, args.episodes)
    for name, from_x in (("as trained", None), (f"east past x {args.from_x:g}", args.from_x)):
      run = runner(policy.config, policy.action_size, from_x)
      r = jax.tree.map(np.asarray, run(policy.hl_params, policy.ll_params, keys))
      parked = r["timed_out"] & (r["end_x"] > goal_x - 2.0)
      print(f"member {m} (seed {policy.config.member_seeds[m]}) {name:>16}: success "
            f"{r['success'].mean():6.1%}  parked {parked.mean():6.1%}  "
            f"end x {r['end_x'].mean():5.2f} m  ({len(keys)} held-out episodes)", flush=True)


if __name__ == "__main__":
  main()
