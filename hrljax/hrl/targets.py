"""From a rollout's blocks to each level's advantages and value targets.

LL: one sample per LL step, rewarded by the guiding reward (or the task reward for the
`hrl-noguide` and flat agents) plus an optional reward on falling (an episode that terminates
without reaching the goal), discounted every step by gamma^L; in 'block' mode the discount
across every subgoal boundary is gamma^L times a boundary factor (0: cut). HL: one sample per
block, rewarded by the block's summed task reward (plus an optional reward in the block that
reaches the goal) and discounted once per block by gamma^H. Both bootstrap on truncation (from
the final observation's value) and never on termination; the LL, with `goal='bootstrap'`, also
where the episode ends at the goal (its own task, following subgoals, goes on).
"""

from __future__ import annotations

import typing

import jax
import jax.numpy as jnp

from hrljax.hrl import losses
from hrljax.hrl.config import LLGoal, PPOConfig
from hrljax.hrl.rollout import Block


def _gae_batch(r, v, v_tp1, discount, cont, lam):
  """`losses.gae` over a batch: inputs [T, B], outputs advantages and targets [T, B]."""
  return jax.vmap(losses.gae, in_axes=(1, 1, 1, 1, 1, None), out_axes=1)(
      r, v, v_tp1, discount, cont, lam)


def ll_rewards(blocks: Block, reward: str) -> jax.Array:
  """The reward stream the LL is trained on, [n_blocks, k, B]: the guiding reward ('guide')
  or the task reward ('task')."""
  if reward not in ("guide", "task"):
    raise ValueError(f"reward must be 'guide' or 'task', got {reward!r}")
  return blocks.ll.guide_reward if reward == "guide" else blocks.ll.task_reward


def ll_targets(blocks: Block, bootstrap: jax.Array, ppo: PPOConfig, reward: str,
               discount_mode: str, boundary_discount: float = 0.0,
               fall_reward: float = 0.0, goal: LLGoal = "terminal"
               ) -> tuple[jax.Array, jax.Array]:
  """LL advantages and value targets, [n_blocks * k, B] (time-major, blocks in order).

  Args:
    blocks: the rollout, stacked [n_blocks] with LL steps [n_blocks, k, B].
    bootstrap: (B,) b^L of the observation after the rollout, under the next subgoal.
    ppo: the LL's PPO settings (discount, lambda, reward scale).
    reward: 'guide' or 'task'.
    discount_mode: 'constant' or 'block' (the discount across subgoal boundaries is
      gamma^L * `boundary_discount`).
    boundary_discount: in 'block' mode, the factor on gamma^L from a block's last step to the
      next block's first: 0 cuts (every subgoal an independent task), 1 is 'constant'.
    fall_reward: added to the reward of a step whose episode terminated without success (the
      walker fell); negative makes falling cost the LL even where the discount is cut.
    goal: 'terminal' ends the return where the episode ends at the goal; 'bootstrap'
      bootstraps there from the last observation's value, as on truncation (`LLGoal`).
  """
  if goal not in typing.get_args(LLGoal):
    raise ValueError(f"goal must be one of {typing.get_args(LLGoal)}, got {goal!r}")
  s = blocks.ll
  n, k, b = s.value.shape
  fell = s.terminated & ~s.success
  r = (ll_rewards(blocks, reward) + fall_reward * fell) * ppo.reward_scale
  cut = fell if goal == "bootstrap" else s.terminated
  goes_on = s.truncated | (s.terminated & ~cut)
  next_first = jnp.concatenate([s.value[1:, 0], bootstrap[None]], axis=0)
  last_next = jnp.where(goes_on[:, -1], blocks.ll_value_end, next_first)
  v_tp1 = jnp.concatenate([s.value[:, 1:], last_next[:, None]], axis=1)
  ends = s.terminated | s.truncated
  discount = ppo.discount * (1.0 - cut)
  cont = 1.0 - ends
  if discount_mode == "block":
    last = (jnp.arange(k) == k - 1)[None, :, None]
    discount = jnp.where(last, boundary_discount * discount, discount)
  flat = lambda x: x.reshape((n * k, b))
  return _gae_batch(flat(r), flat(s.value), flat(v_tp1), flat(discount), flat(cont),
                    ppo.gae_lambda)


def hl_rewards(blocks: Block) -> tuple[jax.Array, jax.Array, jax.Array]:
  """Each block's summed task reward and whether its episode terminated / truncated in it.

  Returns:
    rewards, terminated, truncated: [n_blocks, B].
  """
  s = blocks.ll
  return (jnp.sum(s.task_reward, axis=1), jnp.any(s.terminated, axis=1),
          jnp.any(s.truncated, axis=1))


def hl_targets(blocks: Block, bootstrap: jax.Array, ppo: PPOConfig,
               goal_reward: float = 0.0) -> tuple[jax.Array, jax.Array]:
  """HL advantages and value targets, [n_blocks, B].

  Args:
    blocks: the rollout, stacked [n_blocks].
    bootstrap: (B,) b^H of the decision after the rollout.
    ppo: the HL's PPO settings; `discount` is gamma^H, applied once per block.
    goal_reward: added to the reward of a block in which the episode reaches the goal.
  """
  r, term, trunc = hl_rewards(blocks)
  r = r + goal_reward * jnp.any(blocks.ll.success, axis=1)
  v = blocks.decision.value
  v_tp1 = jnp.where(trunc, blocks.hl_value_end, jnp.concatenate([v[1:], bootstrap[None]]))
  return _gae_batch(r * ppo.reward_scale, v, v_tp1, ppo.discount * (1.0 - term),
                    1.0 - (term | trunc), ppo.gae_lambda)
