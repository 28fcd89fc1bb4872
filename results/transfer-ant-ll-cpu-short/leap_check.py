"""How high the ants of this page's runs throw their torsos, on 16 held-out episodes per member.

    PYTHONPATH=. python results/transfer-ant-ll-cpu-short/leap_check.py ARM [ARM ...]

(from the repository root, with `runs/studies-cpu-ant/transfer-ant-ll/ARM` present). Greedy at
both levels, the same reset keys as `experiments.paths --episodes 16`. Per member: episodes
whose torso rose above the walls' top (`wall_height`, 1 m), the median and largest peak height,
and episodes that crossed a jutting wall's x with the torso above the top, i.e. over the wall.
Run at commit f67536d, before the Ant's episode ended above 1 m (`walkers.ANT_MAX_TORSO_HEIGHT`);
at later commits such an episode ends on the step the torso passes 1 m, so the last count is 0.
"""

import sys

import jax
import numpy as np

from experiments import paths
from hrljax.envs import arena, make_env
from hrljax.policy import load_policy

RUNS = "runs/studies-cpu-ant/transfer-ant-ll/"
EPISODES = 16


def check(arm: str, member: int) -> str:
  """One member's line: peak torso heights and crossings over a wall."""
  policy = load_policy(RUNS + arm, member=member)
  cfg = policy.config
  top = cfg.env.arena.wall_height
  keys = paths.reset_keys(policy, 0, EPISODES)
  env = make_env(cfg.body, layouts="eval", config=cfg.env)
  act, advance = jax.jit(jax.vmap(policy.act)), jax.jit(jax.vmap(env.advance))
  state = jax.vmap(env.reset)(keys)
  carry = jax.vmap(lambda _: policy.initial_carry())(keys)
  walls = np.asarray(jax.vmap(lambda i: arena.wall_rects(
      jax.tree.map(lambda x: x[i], env.pool), cfg.env.arena))(state.info.layout))
  alive, peak = np.ones(EPISODES, bool), np.zeros(EPISODES)
  over = np.zeros(EPISODES, bool)
  before = np.asarray(state.data.qpos[:, :3])
  for t in range(cfg.env.time_limit):
    action, carry = act(state.obs, jax.vmap(lambda k: jax.random.fold_in(k, t))(keys), carry)
    state = advance(state, action)
    now = np.asarray(state.data.qpos[:, :3])
    peak = np.where(alive, np.maximum(peak, now[:, 2]), peak)
    crossed = ((before[:, None, 0] < walls[:, :, 1]) & (now[:, None, 0] >= walls[:, :, 0])).any(1)
    over |= alive & crossed & (now[:, 2] > top)
    before, alive = now, alive & ~np.asarray(state.done)
    if not alive.any():
      break
  return (f"{arm} member {member}: torso above {top} m in {(peak > top).sum()}/{EPISODES}"
          f" episodes, peak median {np.median(peak):.2f} m, max {peak.max():.2f} m; over a wall"
          f" in {over.sum()}/{EPISODES}")


if __name__ == "__main__":
  for name in sys.argv[1:]:
    for m in (0, 1):
      print(check(name, m))
