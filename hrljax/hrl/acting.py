"""How one env acts with both levels: the one acting path of training, evaluation, `Policy`,
rendering and the experiments.

`Actor` binds the agent's spec, the block length `k` and both levels into single-env functions:
`decide` (the HL's subgoal for the coming block), `ll_act` (the LL's action under a subgoal)
and their values. The training rollout (`hrljax.hrl.rollout`) `vmap`s them over the env batch
and scans `k` LL steps per decision; `Actor.act` is the same step for one env outside a scan,
with the block clock (`BlockClock`) deciding when the HL picks again.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from hrljax.envs.config import EnvConfig
from hrljax.envs.corridor import Obs
from hrljax.hrl import networks, scripted
from hrljax.hrl.agent import HighLevel, LevelParams, LowLevel
from hrljax.hrl.config import AgentSpec, TrainConfig


@struct.dataclass
class Decision:
  """The HL's choice for one env's coming block (flat agents: subgoal 0, unused); batched by
  the rollout to (B, ...) and stacked to (n_blocks, B, ...).

  Attributes:
    subgoal: () int32 subgoal index.
    logp: () its log-probability.
    value: () the HL value b^H of the decision's observation.
    hl_in: the HL's input at the decision.
    start_pos: (2,) walker position at the decision, metres.
  """

  subgoal: jax.Array
  logp: jax.Array
  value: jax.Array
  hl_in: networks.HLInput
  start_pos: jax.Array


@struct.dataclass
class LLAct:
  """The LL's action in one env.

  Attributes:
    inp: the LL input the action was chosen from.
    raw_action: (A,) pre-tanh action.
    action: (A,) the action applied, in [-1, 1].
    logp: () log-probability of `raw_action`.
    value: () b^L of the input.
  """

  inp: networks.LLInput
  raw_action: jax.Array
  action: jax.Array
  logp: jax.Array
  value: jax.Array


@struct.dataclass
class BlockClock:
  """What one env carries between steps outside the rollout's scan.

  Attributes:
    subgoal: () int32 the HL's current subgoal (0 and unused for flat agents).
    step_in_block: () int32 steps taken under it; the HL picks a new subgoal when it is 0.
  """

  subgoal: jax.Array
  step_in_block: jax.Array

  @classmethod
  def start(cls) -> "BlockClock":
    """The clock at an episode's start: the first step begins a block."""
    return cls(subgoal=jnp.zeros((), jnp.int32), step_in_block=jnp.zeros((), jnp.int32))

  @property
  def starts_block(self) -> jax.Array:
    """() bool: the coming step begins a block (the HL decides)."""
    return self.step_in_block == 0


@dataclasses.dataclass(frozen=True)
class Actor:
  """Both levels bound to the agent's spec and the block length.

  Attributes:
    spec: what the agent is (whether it has an HL, what its LL sees).
    k: LL steps per HL decision.
    high: the HL (unused by flat agents; kept but not acting for a scripted HL).
    low: the LL, or the flat policy.
    env: the env's config, whose minimap geometry a scripted HL reads.
  """

  spec: AgentSpec
  k: int
  high: HighLevel
  low: LowLevel
  env: EnvConfig

  def decide(self, hl: LevelParams | None, obs: Obs, key: jax.Array,
             deterministic: bool = False) -> Decision:
    """One env's decision for the coming block: the HL's sample (its mode with
    `deterministic`), the scripted HL's rule (log-probability and value 0: nothing trains
    on them), or a constant subgoal 0 for a flat agent (`hl` None)."""
    hl_in = networks.hl_input(obs)
    zero = jnp.zeros(())
    if hl is None:
      return Decision(subgoal=jnp.zeros((), jnp.int32), logp=zero, value=zero, hl_in=hl_in,
                      start_pos=obs.pos)
    if self.spec.hl_scripted:
      return Decision(subgoal=scripted.subgoal(obs.minimap, obs.pos, self.env), logp=zero,
                      value=self.hl_value(hl, obs), hl_in=hl_in, start_pos=obs.pos)
    subgoal, logp, value = self.high.act(hl, hl_in, key, deterministic)
    return Decision(subgoal=subgoal, logp=logp, value=value, hl_in=hl_in, start_pos=obs.pos)

  def ll_input(self, obs: Obs, subgoal: jax.Array) -> networks.LLInput:
    """One env's LL input under () int32 `subgoal` (ignored by flat agents)."""
    return self.low.input(obs, subgoal if self.spec.hierarchical else None)

  def ll_act(self, ll: LevelParams, obs: Obs, subgoal: jax.Array, key: jax.Array,
             deterministic: bool = False) -> LLAct:
    """One env's LL action under `subgoal`: a sample, or the mode with `deterministic`."""
    inp = self.ll_input(obs, subgoal)
    raw, action, logp, value = self.low.act(ll, inp, key, deterministic)
    return LLAct(inp=inp, raw_action=raw, action=action, logp=logp, value=value)

  def hl_value(self, hl: LevelParams, obs: Obs) -> jax.Array:
    """() b^H of one env's observation; 0 for the scripted HL (nothing trains on it)."""
    if self.spec.hl_scripted:
      return jnp.zeros(())
    return self.high.value(hl, networks.hl_input(obs))

  def ll_value(self, ll: LevelParams, obs: Obs, subgoal: jax.Array) -> jax.Array:
    """() b^L of one env's observation under `subgoal`."""
    return self.low.value(ll, self.ll_input(obs, subgoal))

  def act(self, hl: LevelParams | None, ll: LevelParams, obs: Obs, clock: BlockClock,
          key: jax.Array, deterministic: bool = True) -> tuple[jax.Array, BlockClock]:
    """One env's step outside the rollout: a new subgoal when `clock` starts a block, the LL's
    (action_size,) action in [-1, 1] under the subgoal, and the clock one step on."""
    key_hl, key_ll = jax.random.split(key)
    subgoal = clock.subgoal
    if hl is not None:
      chosen = self.decide(hl, obs, key_hl, deterministic).subgoal
      subgoal = jnp.where(clock.starts_block, chosen, clock.subgoal).astype(jnp.int32)
    action = self.ll_act(ll, obs, subgoal, key_ll, deterministic).action
    return action, BlockClock(subgoal=subgoal, step_in_block=(clock.step_in_block + 1) % self.k)


def make_actor(cfg: TrainConfig, action_size: int) -> Actor:
  """The actor of a training config for a body with `action_size` actuators."""
  spec = cfg.agent_spec
  return Actor(spec=spec, k=cfg.k, high=HighLevel(cfg.net),
               low=LowLevel(cfg.net, action_size, with_minimap=spec.ll_minimap), env=cfg.env)
