"""The PPO update of one level: epochs of shuffled minibatches, all inside `lax.scan`."""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hrljax.hrl import losses
from hrljax.hrl.agent import LevelParams, Nets
from hrljax.hrl.config import PPOConfig


@struct.dataclass
class Samples:
  """N training samples of one level (flattened over time and envs).

  Attributes:
    inp: the level's inputs, (N, ...).
    action: (N, ...) what was chosen: pre-tanh actions (LL) or subgoal indices (HL).
    logp: (N,) log-probability under the acting policy.
    adv: (N,) advantages.
    target: (N,) value targets.
    weight: (N,) 1 for real samples, 0 for padding.
  """

  inp: Any
  action: jax.Array
  logp: jax.Array
  adv: jax.Array
  target: jax.Array
  weight: jax.Array


@struct.dataclass
class LevelState:
  """One level's parameters, normaliser and optimiser state.

  Attributes:
    params: networks and normaliser.
    opt_state: optax state of the networks' optimiser.
  """

  params: LevelParams
  opt_state: Any


Evaluate = Callable[[Nets, Any, Any, jax.Array, jax.Array],
                    tuple[jax.Array, jax.Array, jax.Array]]
"""(nets, normalizer, inputs, actions, key) -> (logp, entropy, value)."""


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
  """Global-norm clipping, then Adam."""
  return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.learning_rate))


def entropy_cost(cfg: PPOConfig, update: jax.Array, first: int, last: int) -> jax.Array:
  """The entropy bonus's weight at update number `update` (): `cfg.entropy_cost`, or with
  `cfg.entropy_cost_final` set, optax's linear schedule from it at update `first` (the level's
  first trained update) to `entropy_cost_final` at update `last` (the run's last), held
  outside that span."""
  if cfg.entropy_cost_final is None:
    return jnp.asarray(cfg.entropy_cost, jnp.float32)
  schedule = optax.linear_schedule(cfg.entropy_cost, cfg.entropy_cost_final,
                                   transition_steps=max(1, last - first),
                                   transition_begin=first)
  return schedule(update)


def _loss(nets: Nets, normalizer: Any, mb: Samples, key: jax.Array, evaluate: Evaluate,
          cfg: PPOConfig, entropy_weight: jax.Array) -> tuple[jax.Array, losses.PPOTerms]:
  logp, entropy, value = evaluate(nets, normalizer, mb.inp, mb.action, key)
  terms = losses.ppo_loss(logp, mb.logp, mb.adv, value, mb.target, entropy, mb.weight,
                          cfg.clip_eps, cfg.value_cost, entropy_weight, cfg.normalize_advantage,
                          cfg.entropy_floor, cfg.entropy_floor_cost)
  return terms.total, terms


def update(level: LevelState, samples: Samples, key: jax.Array, evaluate: Evaluate,
           optimizer: optax.GradientTransformation, cfg: PPOConfig,
           entropy_weight: jax.Array | None = None) -> tuple[LevelState, losses.PPOTerms]:
  """`cfg.update_epochs` passes of `cfg.num_minibatches` minibatches over `samples`.

  `entropy_weight` () replaces `cfg.entropy_cost` when given (a schedule's value, `entropy_cost`).

  Returns:
    The updated level and the loss terms averaged over all minibatches.
  """
  n = samples.weight.shape[0]
  m = cfg.num_minibatches
  normalizer = level.params.normalizer
  if entropy_weight is None:
    entropy_weight = jnp.asarray(cfg.entropy_cost, jnp.float32)

  def minibatch(carry, xs):
    nets, opt_state = carry
    mb, key = xs
    grads, terms = jax.grad(_loss, has_aux=True)(nets, normalizer, mb, key, evaluate, cfg,
                                                 entropy_weight)
    updates, opt_state = optimizer.update(grads, opt_state, nets)
    return (optax.apply_updates(nets, updates), opt_state), terms

  def epoch(carry, key):
    key_perm, key_mb = jax.random.split(key)
    perm = jax.random.permutation(key_perm, n)
    shuffled = jax.tree.map(lambda x: x[perm].reshape((m, n // m) + x.shape[1:]), samples)
    return jax.lax.scan(minibatch, carry, (shuffled, jax.random.split(key_mb, m)))

  (nets, opt_state), terms = jax.lax.scan(
      epoch, (level.params.nets, level.opt_state), jax.random.split(key, cfg.update_epochs))
  new = LevelState(params=level.params.replace(nets=nets), opt_state=opt_state)
  return new, jax.tree.map(jnp.mean, terms)
