"""The hierarchical rollout: an outer `lax.scan` over HL decisions around an inner `lax.scan`
over the k LL steps of each subgoal block, over a batch of envs.

Episodes restart only at block boundaries: an env whose episode ends inside a block is held
(its state frozen, its steps marked invalid) until the block ends, so every HL decision is
taken at an episode's block start and an episode that ends mid-block ends its HL transition
there. Arrays are time-major: `[k, B, ...]` inside a block, `[n_blocks, ...]` outside. How
each env acts is `hrljax.hrl.acting.Actor`'s single-env functions, `vmap`ped here once.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct

from hrljax.envs.corridor import CorridorEnv, State
from hrljax.hrl import guiding, networks
from hrljax.hrl.acting import Actor, Decision
from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import GuideForm, GuideMetric


@struct.dataclass
class Carry:
  """What the rollout carries from one block to the next.

  Attributes:
    env: (B,) env states, at a block boundary, finished episodes already restarted.
    decision: the HL decision for the coming block.
    rng: key for actions and subgoals.
  """

  env: State
  decision: Decision
  rng: jax.Array


@struct.dataclass
class LLStep:
  """One LL step of every env, (B, ...).

  Attributes:
    inp: the LL input the action was chosen from.
    raw_action: (B, A) pre-tanh action.
    logp: (B,) its log-probability.
    value: (B,) b^L of the input.
    task_reward: (B,) forward-velocity reward (0 on invalid steps).
    guide_reward: (B,) guiding reward (0 on invalid steps).
    terminated: (B,) the episode terminated on this step.
    truncated: (B,) the episode hit its time limit on this step.
    success: (B,) the walker reached the goal on this step.
    unstable: (B,) the env's physics went non-finite on this step (the episode terminated).
    valid: (B,) the episode was still running when this step began.
    pos: (B, 2) walker position after the step, metres.
    episode_return: (B,) task return of the episode up to this step.
  """

  inp: networks.LLInput
  raw_action: jax.Array
  logp: jax.Array
  value: jax.Array
  task_reward: jax.Array
  guide_reward: jax.Array
  terminated: jax.Array
  truncated: jax.Array
  success: jax.Array
  unstable: jax.Array
  valid: jax.Array
  pos: jax.Array
  episode_return: jax.Array


@struct.dataclass
class Block:
  """One subgoal block of every env.

  Attributes:
    ll: the k LL steps, [k, B, ...].
    decision: the HL decision the block followed.
    ll_value_end: (B,) b^L of the block's final observation, before any restart.
    hl_value_end: (B,) b^H of the same observation.
  """

  ll: LLStep
  decision: Decision
  ll_value_end: jax.Array
  hl_value_end: jax.Array


def _env_keys(key: jax.Array, env: State) -> jax.Array:
  """(B, 2) one key per env of the batch `env`."""
  return jax.random.split(key, env.reward.shape[0])


@dataclasses.dataclass(frozen=True)
class Rollout:
  """Binds an env and the actor into the rollout's pure functions over a batch of envs.

  Attributes:
    env: the env (its layout pool: training or held-out).
    actor: how one env acts; its `k` is the inner scan's length.
    guide_metric: the guiding reward's quasi-metric.
    guide_form: how the guiding reward is spread over a block's steps.
  """

  env: CorridorEnv
  actor: Actor
  guide_metric: GuideMetric
  guide_form: GuideForm = "average"

  def decide(self, hl: LevelParams | None, env: State, key: jax.Array,
             deterministic: bool = False) -> Decision:
    """The HL's decisions for a batch of env states (constant ones for flat agents)."""
    decide = lambda obs, key: self.actor.decide(hl, obs, key, deterministic)
    return jax.vmap(decide)(env.obs, _env_keys(key, env))

  def ll_values(self, ll: LevelParams, env: State, subgoal: jax.Array) -> jax.Array:
    """(B,) b^L of a batch of env states under `subgoal` (B,)."""
    return jax.vmap(self.actor.ll_value, in_axes=(None, 0, 0))(ll, env.obs, subgoal)

  def restart(self, env: State) -> State:
    """Starts a fresh episode in every env whose episode is over."""
    keys = jax.vmap(jax.random.split)(env.info.rng)
    fresh = jax.vmap(self.env.reset)(keys[:, 0])
    return jax.vmap(self.env.where)(env.done, fresh, env)

  def _ll_step(self, ll: LevelParams, decision: Decision, deterministic: bool,
               env: State, key: jax.Array) -> tuple[State, LLStep]:
    with jax.named_scope("ll_act"):
      act = jax.vmap(lambda obs, goal, key: self.actor.ll_act(ll, obs, goal, key, deterministic))(
          env.obs, decision.subgoal, _env_keys(key, env))
    active = ~env.done
    with jax.named_scope("env_step"):
      stepped = jax.vmap(self.env.where)(active, jax.vmap(self.env.advance)(env, act.action),
                                         env)
    reward = functools.partial(guiding.step_reward, self.guide_form, k=self.actor.k,
                               metric=self.guide_metric)
    guide = jax.vmap(reward)(env.obs.pos, stepped.obs.pos, decision.start_pos,
                             decision.subgoal)
    info = stepped.info
    step = LLStep(inp=act.inp, raw_action=act.raw_action, logp=act.logp, value=act.value,
                  task_reward=jnp.where(active, stepped.reward, 0.0),
                  guide_reward=jnp.where(active, guide, 0.0),
                  terminated=active & info.terminated, truncated=active & info.truncated,
                  success=active & info.success, unstable=active & info.unstable,
                  valid=active, pos=stepped.obs.pos,
                  episode_return=info.episode_return)
    return stepped, step

  def block(self, hl: LevelParams | None, ll: LevelParams, carry: Carry,
            deterministic: bool = False, restart: bool = True) -> tuple[Carry, Block]:
    """`actor.k` LL steps under the carried decision, then a new decision for the next block."""
    rng, key_steps, key_hl = jax.random.split(carry.rng, 3)
    k = self.actor.k
    step = lambda env, key: self._ll_step(ll, carry.decision, deterministic, env, key)
    env, steps = jax.lax.scan(step, carry.env, jax.random.split(key_steps, k), length=k)
    ll_end = self.ll_values(ll, env, carry.decision.subgoal)
    hl_end = (jax.vmap(self.actor.hl_value, in_axes=(None, 0))(hl, env.obs) if hl is not None
              else jnp.zeros_like(ll_end))
    if restart:
      with jax.named_scope("restart"):
        env = self.restart(env)
    with jax.named_scope("hl_act"):
      decision = self.decide(hl, env, key_hl, deterministic)
    block = Block(ll=steps, decision=carry.decision, ll_value_end=ll_end, hl_value_end=hl_end)
    return Carry(env=env, decision=decision, rng=rng), block

  def start(self, hl: LevelParams | None, key: jax.Array, num_envs: int,
            stagger: bool = False, deterministic: bool = False) -> Carry:
    """Resets `num_envs` envs and takes the first decision (the HL's mode with
    `deterministic`, as evaluation does).

    With `stagger`, each env's first episode starts at a random step count in
    [0, time_limit), so that the batch's episodes do not all end (and restart) together; these
    shortened episodes carry a NaN episode return, which keeps them out of the episode
    statistics (the rewards they earn are unaffected). That NaN has the dtype of a stepped
    env's return (not a weak type), so the first update and the next share one trace.
    """
    key_env, key_hl, key_stagger, rng = jax.random.split(key, 4)
    states = jax.vmap(self.env.reset)(jax.random.split(key_env, num_envs))
    if stagger:
      offset = jax.random.randint(key_stagger, (num_envs,), 0, self.env.cfg.time_limit)
      states = states.replace(info=states.info.replace(
          step=offset.astype(jnp.int32),
          episode_return=jnp.full((num_envs,), jnp.nan, states.info.episode_return.dtype)))
    return Carry(env=states, decision=self.decide(hl, states, key_hl, deterministic), rng=rng)

  def run(self, hl: LevelParams | None, ll: LevelParams, carry: Carry, n_blocks: int,
          deterministic: bool = False, restart: bool = True) -> tuple[Carry, Block]:
    """`n_blocks` blocks; the returned `Block` is stacked along a leading [n_blocks] axis."""
    body = lambda c, _: self.block(hl, ll, c, deterministic, restart)
    return jax.lax.scan(body, carry, None, length=n_blocks)
