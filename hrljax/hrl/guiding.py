"""Subgoals and the guiding reward that grounds them (appendix C and D of the paper).

A subgoal is one of `N_SUBGOALS` world-frame unit directions g_j = (cos(j*pi/4), sin(j*pi/4));
j = 0 points along +x (down the corridor), j = 2 along +y (the corridor's left side).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.hrl.config import N_SUBGOALS

SUBGOAL_DIRECTIONS = np.stack([np.cos(np.arange(N_SUBGOALS) * np.pi / 4),
                               np.sin(np.arange(N_SUBGOALS) * np.pi / 4)], axis=-1)
"""(8, 2) unit vectors of the subgoals, counter-clockwise from +x."""

SUBGOAL_FEATURES = N_SUBGOALS + 2
"""Size of `subgoal_features`: a one-hot of the direction and its angle relative to heading."""


def direction(subgoal: jax.Array) -> jax.Array:
  """The unit world-frame vector (2,) of subgoal index `subgoal` ()."""
  return jnp.asarray(SUBGOAL_DIRECTIONS, jnp.float32)[subgoal]


def dist(delta: jax.Array, goal: jax.Array, metric: str) -> jax.Array:
  """The quasi-metric of Eq. (2) between a displacement and a subgoal vector.

  Args:
    delta: (2,) displacement since the subgoal was set, metres.
    goal: (2,) the subgoal vector (unit length here).
    metric: 'projection' (-delta . g/|g|), 'cosine' (-delta . g / (|delta||g|), 0 when
      delta = 0) or 'euclidean' (|delta - g|).

  Returns:
    () the distance; smaller is better.
  """
  g_norm = jnp.linalg.norm(goal)
  if metric == "projection":
    return -jnp.dot(delta, goal) / g_norm
  if metric == "cosine":
    d_norm = jnp.linalg.norm(delta)
    return -jnp.where(d_norm > 0.0, jnp.dot(delta, goal) / (jnp.maximum(d_norm, 1e-12) * g_norm),
                      0.0)
  if metric == "euclidean":
    return jnp.linalg.norm(delta - goal)
  raise ValueError(f"unknown guide metric {metric!r}; valid: projection, cosine, euclidean")


def guiding_reward(pos_next: jax.Array, block_start: jax.Array, subgoal: jax.Array, k: int,
                   metric: str) -> jax.Array:
  """The dense guiding reward of one LL step: r^L = -(1/k) dist(o_{t+i+1} - o_t, g_t).

  Summed over the k steps of a block it is Eq. (1) of appendix C.

  Args:
    pos_next: (2,) walker position after the step, metres.
    block_start: (2,) walker position when the block's subgoal was set.
    subgoal: () int32 subgoal index.
    k: steps per block.
    metric: the quasi-metric (see `dist`).

  Returns:
    () the reward.
  """
  return -dist(pos_next - block_start, direction(subgoal), metric) / k


def progress_reward(pos_prev: jax.Array, pos_next: jax.Array, block_start: jax.Array,
                    subgoal: jax.Array, metric: str) -> jax.Array:
  """The 'progress' form of the guiding reward: how much one LL step shortened the distance.

  r^L = dist(o_{t+i} - o_t, g_t) - dist(o_{t+i+1} - o_t, g_t). Over a block the rewards
  telescope to dist(0, g_t) - dist(o_{t+k} - o_t, g_t) (for 'projection': the block's
  displacement along g_t), and each step's reward depends only on that step's movement and
  where the block started. Eq. (1)'s 'average' form (`guiding_reward`) instead pays every step
  the whole displacement since the block's start, so an LL that does not see where its block
  started (ours does not) is rewarded for what earlier steps did.

  Args:
    pos_prev: (2,) walker position before the step, metres.
    pos_next: (2,) walker position after the step, metres.
    block_start: (2,) walker position when the block's subgoal was set.
    subgoal: () int32 subgoal index.
    metric: the quasi-metric (see `dist`).

  Returns:
    () the reward.
  """
  goal = direction(subgoal)
  return (dist(pos_prev - block_start, goal, metric)
          - dist(pos_next - block_start, goal, metric))


def step_reward(form: str, pos_prev: jax.Array, pos_next: jax.Array, block_start: jax.Array,
                subgoal: jax.Array, k: int, metric: str) -> jax.Array:
  """The guiding reward of one LL step in `form` ('average': Eq. (1), `guiding_reward`;
  'progress': `progress_reward`); shapes as there."""
  if form == "average":
    return guiding_reward(pos_next, block_start, subgoal, k, metric)
  if form == "progress":
    return progress_reward(pos_prev, pos_next, block_start, subgoal, metric)
  raise ValueError(f"unknown guide form {form!r}; valid: average, progress")


def subgoal_features(subgoal: jax.Array, heading: jax.Array) -> jax.Array:
  """What the LL sees of its subgoal: (SUBGOAL_FEATURES,).

  A one-hot of the world direction, then (cos, sin) of the subgoal's angle minus the walker's
  heading, so the LL can relate the subgoal to its own body frame.
  """
  angle = subgoal.astype(jnp.float32) * (jnp.pi / 4) - heading
  return jnp.concatenate([jax.nn.one_hot(subgoal, N_SUBGOALS),
                          jnp.stack([jnp.cos(angle), jnp.sin(angle)])])
