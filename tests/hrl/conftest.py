"""Session fixtures: the compiled trainers that the rollout, freezing and learning tests share.

Compiling one update takes a minute or more on CPU, so the suite compiles one update per frozen
level and one with an HL warm-up, one `init` and one rollout, all on the same tiny config, and
every test reuses them.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import pytest

from hrljax.envs import make_config
from hrljax.hrl.config import TrainConfig
from hrljax.hrl.rollout import Block, Carry
from hrljax.hrl.trainer import Metrics, Trainer, TrainState, make_train

TINY = TrainConfig(body="ball", env=make_config("short"), num_envs=32, blocks_per_rollout=2,
                   k=20, ll_discount_mode="block", eval_envs=4)
"""Ball in the short arena: 32 envs, 2 blocks of 20 steps per update (1280 LL and 64 HL samples,
which the default minibatch counts divide). With 'block' discounting every subgoal is its own
1 s task, which the LL learns within a few dozen updates (see `test_learning.py`); with 8 envs
and k = 5 it did not learn in 40 updates (a 0.25 s block barely moves the ball)."""


@dataclasses.dataclass(frozen=True)
class Compiled:
  """A trainer with its jitted update."""

  trainer: Trainer
  update: Callable[[TrainState], tuple[TrainState, Metrics]]


def _compiled(**changes) -> Compiled:
  trainer = make_train(dataclasses.replace(TINY, **changes))
  return Compiled(trainer=trainer, update=jax.jit(trainer.update))


@pytest.fixture(scope="session")
def hl_frozen() -> Compiled:
  """The tiny config with the HL frozen: only the LL learns."""
  return _compiled(freeze_hl=True)


@pytest.fixture(scope="session")
def ll_frozen() -> Compiled:
  """The tiny config with the LL frozen: only the HL learns."""
  return _compiled(freeze_ll=True)


@pytest.fixture(scope="session")
def hl_warmup() -> Compiled:
  """The tiny config with a one-update HL warm-up: the LL learns alone for one update."""
  return _compiled(hl_warmup_steps=TINY.steps_per_update)


@pytest.fixture(scope="session")
def init(hl_frozen) -> Callable[[jax.Array], TrainState]:
  """The jitted `init` of the tiny config. Its states also suit `ll_frozen`, whose config
  differs only in which level is frozen (init does not depend on that)."""
  return jax.jit(hl_frozen.trainer.init)


@pytest.fixture(scope="session")
def state0(init) -> TrainState:
  """A fresh training state of the tiny config."""
  return init(jax.random.PRNGKey(0))


@pytest.fixture(scope="session")
def rollout(hl_frozen) -> Callable[[TrainState, Carry], tuple[Carry, Block]]:
  """The jitted rollout of one update, from a state's parameters and a carry."""
  trainer = hl_frozen.trainer

  @jax.jit
  def run(state: TrainState, carry: Carry) -> tuple[Carry, Block]:
    return trainer.rollout.run(state.hl.params, state.ll.params, carry,
                               trainer.cfg.blocks_per_rollout)

  return run
