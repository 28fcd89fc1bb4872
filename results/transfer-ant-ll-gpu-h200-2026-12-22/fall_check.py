"""How this page's ant episodes end, on 32 held-out episodes per member.

    PYTHONPATH=. python results/transfer-ant-ll-gpu-h200-2026-12-22/fall_check.py RUN [RUN ...]

RUN: a run directory with a checkpoint (the arms of `transfer-ant-ll-resume.tgz`, which did not
fit the repository: see the README). Greedy at both levels, the reset keys of
`experiments.paths --episodes 32`. Per member: how many episodes ended by success, by the time
limit, by the torso below the Ant's lower bound, above its 1 m bound, or flipped
(`CorridorEnv._fallen`'s three tests, read at the step the episode ended), and the median step
they ended on.
"""

import sys

import jax
import numpy as np

from experiments import paths
from hrljax.envs import make_env
from hrljax.policy import load_policy

EPISODES = 32


def check(run: str, member: int) -> str:
  """One member's line: episodes per way of ending, and the median length."""
  policy = load_policy(run, member=member)
  cfg = policy.config
  env = make_env(cfg.body, layouts="eval", config=cfg.env)
  walker = env.walker
  keys = paths.reset_keys(policy, 0, EPISODES)
  act, advance = jax.jit(jax.vmap(policy.act)), jax.jit(jax.vmap(env.advance))
  pose = jax.jit(jax.vmap(env.root_pose))
  state = jax.vmap(env.reset)(keys)
  carry = jax.vmap(lambda _: policy.initial_carry())(keys)
  alive = np.ones(EPISODES, bool)
  end = np.full(EPISODES, cfg.env.time_limit)
  how = np.array(["time limit"] * EPISODES, dtype=object)
  for t in range(cfg.env.time_limit):
    action, carry = act(state.obs, jax.vmap(lambda k: jax.random.fold_in(k, t))(keys), carry)
    state = advance(state, action)
    done = alive & np.asarray(state.done)
    if done.any():
      p = pose(state.data.qpos)
      z, up = np.asarray(p.pos[:, 2]), np.asarray(p.up_z)
      cause = np.where(np.asarray(state.info.success), "success",
                       np.where(z < walker.min_torso_height, "torso low",
                                np.where(z > walker.max_torso_height, "torso above 1 m",
                                         np.where(up < 0, "flipped", "time limit"))))
      how = np.where(done, cause, how)
      end = np.where(done, t + 1, end)
    alive &= ~done
    if not alive.any():
      break
  counts = {c: int((how == c).sum()) for c in ("success", "time limit", "torso low",
                                               "torso above 1 m", "flipped")}
  return (f"{run} member {member}: " + ", ".join(f"{c} {n}" for c, n in counts.items())
          + f" of {EPISODES}; median length {np.median(end):.0f} steps")


if __name__ == "__main__":
  for name in sys.argv[1:]:
    for m in range(load_policy(name).config.population_size):
      print(check(name, m), flush=True)
