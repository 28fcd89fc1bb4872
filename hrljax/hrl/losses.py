"""GAE and the clipped PPO loss, written for one sequence / one minibatch (rlax style).

Time subscripts in names: `r_t` is the reward of step t, `v_tp1` the value bootstrapped after
it, `discount_t` the discount between t and t+1 (0 where the episode terminated).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def gae(r_t: jax.Array, v_t: jax.Array, v_tp1: jax.Array, discount_t: jax.Array,
        continue_t: jax.Array, lam: float) -> tuple[jax.Array, jax.Array]:
  """Generalised advantage estimation over one sequence of T steps.

  delta_t = r_t + discount_t * v_tp1 - v_t and
  A_t = delta_t + discount_t * lam * continue_t * A_{t+1}, with A_T = 0.

  `v_tp1` is given per step (not shifted from `v_t`) so that a step can bootstrap from a value
  other than the next step's, e.g. the final observation of a truncated episode. `continue_t`
  is 0 where the sequence of the episode ends after step t (terminated or truncated), so
  advantages never leak across episodes; `discount_t` is 0 on termination only, so truncated
  steps still bootstrap from `v_tp1`.

  Args:
    r_t: (T,) rewards.
    v_t: (T,) values of the states the actions were taken in.
    v_tp1: (T,) values to bootstrap from after each step.
    discount_t: (T,) discounts.
    continue_t: (T,) 1 where the same episode goes on at t+1, else 0.
    lam: GAE's lambda.

  Returns:
    advantages (T,) and value targets (T,) = advantages + v_t.
  """
  delta_t = r_t + discount_t * v_tp1 - v_t

  def backward(acc, xs):
    delta, discount, cont = xs
    acc = delta + discount * lam * cont * acc
    return acc, acc

  _, adv_t = jax.lax.scan(backward, jnp.zeros_like(r_t[0]), (delta_t, discount_t, continue_t),
                          reverse=True)
  return adv_t, adv_t + v_t


@struct.dataclass
class PPOTerms:
  """The parts of one PPO loss evaluation (all scalars).

  Attributes:
    total: the loss that is minimised.
    policy: the clipped surrogate loss.
    value: the value loss, 0.5 * mean squared error (before `value_cost`).
    entropy: the mean policy entropy (before `entropy_cost`).
    approx_kl: mean of (ratio - 1) - log(ratio), a non-negative KL estimate.
    clip_fraction: fraction of samples whose ratio lay outside the clip range.
  """

  total: jax.Array
  policy: jax.Array
  value: jax.Array
  entropy: jax.Array
  approx_kl: jax.Array
  clip_fraction: jax.Array


def _masked_mean(x: jax.Array, w: jax.Array) -> jax.Array:
  return jnp.sum(x * w) / jnp.maximum(jnp.sum(w), 1.0)


def ppo_loss(logp: jax.Array, logp_old: jax.Array, adv: jax.Array, value: jax.Array,
             target: jax.Array, entropy: jax.Array, weight: jax.Array, clip_eps: float,
             value_cost: float, entropy_cost: float, normalize_advantage: bool,
             entropy_floor: float | None = None, entropy_floor_cost: float = 0.0) -> PPOTerms:
  """The clipped-surrogate PPO loss of one minibatch of N samples.

  Args:
    logp: (N,) log-probabilities of the taken actions under the current policy.
    logp_old: (N,) the same under the policy that acted.
    adv: (N,) advantages.
    value: (N,) current value predictions.
    target: (N,) value targets.
    entropy: (N,) policy entropies.
    weight: (N,) 1 for real samples, 0 for padding (steps of an episode already over).
    clip_eps: ratio clip.
    value_cost: weight of the value loss.
    entropy_cost: weight of the entropy bonus.
    normalize_advantage: standardise `adv` over the real samples first.
    entropy_floor: None, or nats: the square of the mean entropy's shortfall below it, times
      `entropy_floor_cost`, is added to the loss (nothing above it).
    entropy_floor_cost: the weight of that squared shortfall.

  Returns:
    The loss and its terms.
  """
  if normalize_advantage:
    mean = _masked_mean(adv, weight)
    std = jnp.sqrt(_masked_mean((adv - mean) ** 2, weight))
    adv = (adv - mean) / (std + 1e-8)
  log_ratio = logp - logp_old
  ratio = jnp.exp(log_ratio)
  surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * adv)
  policy = -_masked_mean(surrogate, weight)
  value_loss = 0.5 * _masked_mean((value - target) ** 2, weight)
  ent = _masked_mean(entropy, weight)
  total = policy + value_cost * value_loss - entropy_cost * ent
  if entropy_floor is not None:
    total = total + entropy_floor_cost * jnp.maximum(entropy_floor - ent, 0.0) ** 2
  return PPOTerms(
      total=total,
      policy=policy, value=value_loss, entropy=ent,
      approx_kl=_masked_mean((ratio - 1.0) - log_ratio, weight),
      clip_fraction=_masked_mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32), weight))
