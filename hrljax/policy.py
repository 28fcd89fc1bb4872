"""`hrljax.load_policy(run_dir, member=0)`: a trained agent (one member of a run's
population) that acts in one env, outside training.

    policy = hrljax.load_policy("runs/hrl-ball-20261213-120000")
    env = make_env(policy.config.body, layouts="eval", config=policy.config.env)
    state, carry = env.reset(key), policy.initial_carry()
    action, carry = policy.act(state.obs, key, carry)

The carry (`hrljax.hrl.acting.BlockClock`) holds the HL's current subgoal and the step within
its block: the HL picks a new subgoal whenever the step is 0, every `k` steps. Normalisers are
applied inside `act`, which is `Actor.act`, the training rollout's single-env step.
"""

from __future__ import annotations

import dataclasses
import functools

import jax

from hrljax.envs.corridor import Obs
from hrljax.hrl.acting import BlockClock, make_actor
from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import TrainConfig
from hrljax.run.errors import UserError
from hrljax.run.rundir import load_population


@dataclasses.dataclass(frozen=True)
class Policy:
  """A trained agent.

  Attributes:
    config: the run's `TrainConfig`.
    hl_params: the HL's `LevelParams` (networks and normaliser); None for flat agents.
    ll_params: the LL's (or the flat policy's) `LevelParams`.
    update: the update the parameters were saved at.
    action_size: the body's number of actuators.
    deterministic: act greedily (the mode at both levels), as evaluation does.
    member: the population member these parameters are (0 for a single-seed run).
  """

  config: TrainConfig
  hl_params: LevelParams | None
  ll_params: LevelParams
  update: int
  action_size: int
  deterministic: bool = True
  member: int = 0

  @property
  def seed(self) -> int:
    """The member's training seed."""
    return self.config.member_seeds[self.member]

  def initial_carry(self) -> BlockClock:
    """The carry at an episode's start (a subgoal is chosen at the first step)."""
    return BlockClock.start()

  def act(self, obs: Obs, key: jax.Array, carry: BlockClock) -> tuple[jax.Array, BlockClock]:
    """One env's action (action_size,) in [-1, 1] for observation `obs`, and the next carry."""
    return _act(self.config, self.action_size, self.deterministic, self.hl_params,
                self.ll_params, obs, key, carry)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _act(cfg: TrainConfig, action_size: int, deterministic: bool, hl: LevelParams | None,
         ll: LevelParams, obs: Obs, key: jax.Array,
         clock: BlockClock) -> tuple[jax.Array, BlockClock]:
  return make_actor(cfg, action_size).act(hl, ll, obs, clock, key, deterministic)


def load_policy(run_dir: str, deterministic: bool = True, member: int = 0) -> Policy:
  """The agent of population member `member` (default: the first, or only, seed) in a run
  directory's newest checkpoint.

  Raises:
    UserError: when `run_dir` is not a run directory, holds no checkpoint, or has no such
      member.
  """
  cfg, saved, action_size = load_population(run_dir)
  if not 0 <= member < cfg.population_size:
    raise UserError(f"{run_dir} has members 0-{cfg.population_size - 1} (seeds "
                    f"{' '.join(map(str, cfg.member_seeds))}); member {member} does not exist")
  one = lambda tree: None if tree is None else jax.tree.map(lambda x: x[member], tree)
  return Policy(config=cfg, hl_params=one(saved.hl.params) if saved.hl is not None else None,
                ll_params=one(saved.ll.params), update=int(saved.update),
                action_size=action_size, deterministic=deterministic, member=member)
