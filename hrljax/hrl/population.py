"""Populations: several independent runs (seeds) in one jitted training step.

`Population(trainer, size)` maps the trainer's pure functions over a leading member axis with
`jax.vmap`, as PureJaxRL does: every member has its own parameters, normalisers, optimiser
states, env states and keys, and the members never interact. The update counter is shared
(all members step together), so it stays a scalar and the HL warm-up's `lax.cond` stays a
branch instead of becoming a select over members.

Member `i` of a population initialised from `keys[i] = PRNGKey(seed_i)` follows the same
computation as the population of one with `seed_i` (tests/hrl/test_population.py measures how
close XLA's batched kernels keep the two).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from hrljax.hrl.agent import LevelParams
from hrljax.hrl.trainer import EvalMetrics, Metrics, Trainer, TrainState


def _state_axes(state: TrainState, carry: bool) -> TrainState:
  """vmap axes of a population state: member axis 0 everywhere but the shared counter (and a
  carry that is None, when `carry` is False)."""
  return TrainState(hl=None if state.hl is None else 0, ll=0, carry=0 if carry else None,
                    rng=0, update=None)


def member(tree, i: int):
  """Member `i` of a population pytree (every leaf's leading axis indexed)."""
  return jax.tree.map(lambda x: x[i], tree)


def stack(trees: list):
  """A population pytree from its members' pytrees (stacked on a new leading axis)."""
  return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def repeat(tree, size: int):
  """A population pytree whose `size` members are all `tree`."""
  return jax.tree.map(lambda x: jnp.broadcast_to(x, (size,) + x.shape), tree)


@dataclasses.dataclass(frozen=True)
class Population:
  """The trainer's functions over a population of `size` members.

  Attributes:
    trainer: the training configuration's pure functions (one member).
    size: the number of members P.
  """

  trainer: Trainer
  size: int

  def init(self, keys: jax.Array, hl: LevelParams | None = None,
           ll: LevelParams | None = None) -> TrainState:
    """A fresh population state.

    Args:
      keys: (P, 2) one key per member (`PRNGKey(seed_i)`).
      hl: (P, ...) initial HL parameters per member (transfer), or None for fresh ones.
      ll: (P, ...) initial LL parameters per member (transfer), or None.

    Returns:
      The state, every leaf (P, ...) but the scalar update counter.
    """
    self._check(keys)
    hl_axis = None if hl is None else 0
    ll_axis = None if ll is None else 0
    state = jax.vmap(self.trainer.init, in_axes=(0, hl_axis, ll_axis))(keys, hl, ll)
    return state.replace(update=jnp.zeros((), jnp.int32))

  def restart(self, state: TrainState) -> TrainState:
    """Fresh episodes in every member's envs (`Trainer.restart` per member)."""
    return jax.vmap(self.trainer.restart,
                    in_axes=(_state_axes(state, carry=state.carry is not None),),
                    out_axes=_state_axes(state, carry=True))(state)

  def update(self, state: TrainState) -> tuple[TrainState, Metrics]:
    """One training step of every member; metrics are (P,) per scalar."""
    axes = _state_axes(state, carry=True)
    return jax.vmap(self.trainer.update, in_axes=(axes,), out_axes=(axes, 0))(state)

  def evaluate_params(self, hl: LevelParams | None, ll: LevelParams,
                      keys: jax.Array) -> EvalMetrics:
    """`Trainer.evaluate_params` per member: (P, E) per field, member i on `keys[i]`."""
    return jax.vmap(self.trainer.evaluate_params,
                    in_axes=(None if hl is None else 0, 0, 0))(hl, ll, keys)

  def _check(self, keys: jax.Array) -> None:
    if keys.shape[0] != self.size:
      raise ValueError(f"{keys.shape[0]} keys for a population of {self.size}")
