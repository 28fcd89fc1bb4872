"""`make_train(cfg)`: the pure functions of hierarchical training.

`trainer.update(state) -> (state, metrics)` is one whole training step — the hierarchical
rollout over `num_envs` envs and the PPO updates of both levels — and is meant to be wrapped in
`jax.jit` (or `jax.lax.scan` over several updates) by the caller. Nothing in it does I/O.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from flax import struct

from hrljax.envs.corridor import CorridorEnv
from hrljax.envs.walkers import get_walker
from hrljax.hrl import networks, ppo, scripted, targets
from hrljax.hrl.acting import Actor, make_actor
from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import N_SUBGOALS, TrainConfig
from hrljax.hrl.losses import PPOTerms
from hrljax.hrl.rollout import Block, Carry, LLStep, Rollout


@struct.dataclass
class TrainState:
  """Everything training carries; with the config it resumes a run exactly.

  Attributes:
    hl: the HL's parameters, normaliser and optimiser state (None for flat agents).
    ll: the LL's (or the flat policy's).
    carry: the rollout's env states and pending HL decision.
    rng: the training key.
    update: () int32 updates done so far.
  """

  hl: ppo.LevelState | None
  ll: ppo.LevelState
  carry: Carry | None
  rng: jax.Array
  update: jax.Array


@struct.dataclass
class Metrics:
  """What one update reports (scalars).

  Attributes:
    ll: the LL's PPO loss terms (zeros while frozen).
    hl: the HL's PPO loss terms (zeros while frozen or flat).
    task_reward: mean task reward per real LL step.
    guide_reward: mean guiding reward per real LL step.
    hl_reward: mean summed task reward per HL block.
    episodes: episodes that ended during the rollout.
    return_sum: sum of their task returns.
    success_sum: how many of them reached the goal.
    unstable_resets: env steps whose physics went non-finite: each ended its episode, which
      restarted at the block's end, and nothing non-finite was observed.
    skipped_updates: level updates (LL, HL) of this step that were skipped, the level kept as
      it was, because their loss, gradient or result held a NaN or an infinity.
  """

  ll: PPOTerms
  hl: PPOTerms
  task_reward: jax.Array
  guide_reward: jax.Array
  hl_reward: jax.Array
  episodes: jax.Array
  return_sum: jax.Array
  success_sum: jax.Array
  unstable_resets: jax.Array
  skipped_updates: jax.Array


@struct.dataclass
class EvalMetrics:
  """One episode per env on the evaluation pool (held-out layouts unless `make_train` was told
  otherwise), greedy actions at both levels.

  Attributes:
    episode_return: (E,) task return of each env's episode.
    success: (E,) whether it reached the goal.
    length: (E,) its length in env steps.
    x_reached: (E,) the furthest x the walker reached, metres.
    subgoal_counts: (E, 8) how many of the episode's blocks asked for each subgoal direction
      (flat agents: all zeros).
    guide_per_block: (E,) the mean guiding reward summed over a block (in the run's guide
      form: Eq. (1) for 'average', the displacement along the subgoal for 'progress').
    rule_blocks: (E,) how many of the episode's blocks asked for the subgoal the scripted HL
      (`hrljax.hrl.scripted`, the next wall's gap) would have asked for from the same input
      (flat agents: 0).
    fell: (E,) whether the episode ended by the walker's own bounds (`ended_by_fall`).
  """

  episode_return: jax.Array
  success: jax.Array
  length: jax.Array
  x_reached: jax.Array
  subgoal_counts: jax.Array
  guide_per_block: jax.Array
  rule_blocks: jax.Array
  fell: jax.Array


def ended_by_fall(s: LLStep) -> jax.Array:
  """Whether each env's episode ended by the walker's bounds (the Ant's torso too low, above
  its height bound or flipped), not by success, the time limit or unstable physics.

  Args:
    s: the episode's LL steps, every field (T, ..., E) with the env axis last (an evaluation's
      [blocks, k, E]).

  Returns:
    (E,) bool.
  """
  ended = s.terminated & s.valid & ~s.success & ~s.unstable
  return jnp.any(ended.reshape(-1, ended.shape[-1]), axis=0)


def _zero_terms() -> PPOTerms:
  z = jnp.zeros(())
  return PPOTerms(total=z, policy=z, value=z, entropy=z, approx_kl=z, clip_fraction=z)


def _strong(tree):
  """`tree` with every weak type made strong (same dtypes): what a checkpoint restores, so that a
  fresh state and a restored one share one compiled update."""
  return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def _all_finite(tree) -> jax.Array:
  """Whether every floating-point leaf of `tree` is finite: () bool."""
  leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
  return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def _unless_nonfinite(old: ppo.LevelState, new: ppo.LevelState,
                      terms: PPOTerms) -> tuple[ppo.LevelState, jax.Array]:
  """`new`, or `old` when `new` or the loss `terms` hold a NaN or an infinity (a non-finite
  loss or gradient reaches both); and () float32 1.0 when it skipped `new`, else 0.0. A select,
  so a finite update passes through bitwise."""
  ok = _all_finite((new, terms))
  kept = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, old)
  return kept, 1.0 - ok.astype(jnp.float32)


def _flatten(tree, axes: int):
  """Merges the leading `axes` axes of every leaf."""
  return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[axes:]), tree)


@dataclasses.dataclass(frozen=True)
class Trainer:
  """The pure functions of one training configuration.

  Attributes:
    cfg: the training config.
    actor: how one env acts (both levels, the agent's spec, k).
    rollout: the rollout over the training env (training layout pool).
    eval_rollout: the same over the held-out layout pool.
  """

  cfg: TrainConfig
  actor: Actor
  rollout: Rollout
  eval_rollout: Rollout

  @property
  def env(self) -> CorridorEnv:
    """The training env."""
    return self.rollout.env

  @property
  def eval_env(self) -> CorridorEnv:
    """The env on held-out layouts."""
    return self.eval_rollout.env

  @property
  def steps_per_update(self) -> int:
    """Env steps one update consumes (real and held steps alike)."""
    return self.cfg.steps_per_update

  def init_params(self, key: jax.Array) -> tuple[LevelParams | None, LevelParams]:
    """Fresh HL (None for flat agents) and LL parameters with empty normalisers."""
    return fresh_params(self.actor, self.env, key)

  def init_levels(self, key: jax.Array, hl: LevelParams | None = None,
                  ll: LevelParams | None = None) -> tuple[ppo.LevelState | None, ppo.LevelState]:
    """Fresh level states (`fresh_levels`); `hl` / `ll` replace the fresh parameters."""
    return fresh_levels(self.cfg, self.actor, self.env, key, hl, ll)

  def init(self, key: jax.Array, hl: LevelParams | None = None,
           ll: LevelParams | None = None) -> TrainState:
    """A fresh training state; `hl` / `ll` replace the fresh parameters (for transfer)."""
    key_params, rng = jax.random.split(key)
    hl_state, ll_state = self.init_levels(key_params, hl, ll)
    return self.restart(TrainState(hl=hl_state, ll=ll_state, carry=None, rng=rng,
                                   update=jnp.zeros((), jnp.int32)))

  def restart(self, state: TrainState) -> TrainState:
    """Starts fresh episodes in every env (and the HL's first decisions), keyed by the state's
    key. Everything else is kept; the state's carry may be None."""
    rng, key_start = jax.random.split(state.rng)
    hl = state.hl.params if state.hl is not None else None
    carry = self.rollout.start(hl, key_start, self.cfg.num_envs, stagger=True)
    return state.replace(carry=carry, rng=rng)

  def update(self, state: TrainState) -> tuple[TrainState, Metrics]:
    """One training step: a rollout of `blocks_per_rollout` blocks, then PPO at both levels;
    a level whose update turns out non-finite keeps its state (`Metrics.skipped_updates`)."""
    cfg = self.cfg
    rng, key_ll, key_hl = jax.random.split(state.rng, 3)
    hl = state.hl.params if state.hl is not None else None
    with jax.named_scope("rollout"):
      carry, blocks = self.rollout.run(hl, state.ll.params, state.carry,
                                       cfg.blocks_per_rollout)
    ll_state, ll_terms, skipped = state.ll, _zero_terms(), jnp.zeros(())
    if not cfg.freeze_ll:
      with jax.named_scope("ll_ppo"):
        ll_state, ll_terms = self._update_ll(state.ll, blocks, carry, key_ll, state.update)
        ll_state, skipped = _unless_nonfinite(state.ll, ll_state, ll_terms)
    hl_state, hl_terms = state.hl, _zero_terms()
    if state.hl is not None and not (cfg.freeze_hl or cfg.agent_spec.hl_scripted):
      train_hl = lambda: self._update_hl(state.hl, blocks, carry, key_hl, state.update)
      with jax.named_scope("hl_ppo"):
        if cfg.hl_warmup_updates:
          hl_state, hl_terms = jax.lax.cond(state.update < cfg.hl_warmup_updates,
                                            lambda: (state.hl, _zero_terms()), train_hl)
        else:
          hl_state, hl_terms = train_hl()
        hl_state, hl_skipped = _unless_nonfinite(state.hl, hl_state, hl_terms)
        skipped = skipped + hl_skipped
    new = TrainState(hl=hl_state, ll=ll_state, carry=carry, rng=rng, update=state.update + 1)
    return new, self._metrics(blocks, ll_terms, hl_terms, skipped)

  def _update_ll(self, level: ppo.LevelState, blocks: Block, carry: Carry, key: jax.Array,
                 update: jax.Array) -> tuple[ppo.LevelState, PPOTerms]:
    cfg = self.cfg
    boot = self.rollout.ll_values(level.params, carry.env, carry.decision.subgoal)
    adv, target = targets.ll_targets(blocks, boot, cfg.ll, cfg.agent_spec.ll_reward,
                                     cfg.ll_discount_mode, cfg.ll_boundary_discount,
                                     cfg.ll_fall_reward, cfg.ll_goal)
    s = blocks.ll
    samples = ppo.Samples(inp=_flatten(s.inp, 3), action=_flatten(s.raw_action, 3),
                          logp=s.logp.reshape(-1), adv=adv.reshape(-1), target=target.reshape(-1),
                          weight=s.valid.reshape(-1).astype(jnp.float32))
    level = self._with_normalizer(level, samples)
    entropy = ppo.entropy_cost(cfg.ll, update, 0, cfg.num_updates - 1)
    return ppo.update(level, samples, key, self.actor.low.evaluate, ppo.make_optimizer(cfg.ll),
                      cfg.ll, entropy)

  def _update_hl(self, level: ppo.LevelState, blocks: Block, carry: Carry, key: jax.Array,
                 update: jax.Array) -> tuple[ppo.LevelState, PPOTerms]:
    cfg = self.cfg
    adv, target = targets.hl_targets(blocks, carry.decision.value, cfg.hl, cfg.hl_goal_reward)
    d = blocks.decision
    samples = ppo.Samples(inp=_flatten(d.hl_in, 2), action=d.subgoal.reshape(-1),
                          logp=d.logp.reshape(-1), adv=adv.reshape(-1), target=target.reshape(-1),
                          weight=jnp.ones_like(d.logp).reshape(-1))
    level = self._with_normalizer(level, samples)
    entropy = ppo.entropy_cost(cfg.hl, update, cfg.hl_warmup_updates, cfg.num_updates - 1)
    return ppo.update(level, samples, key, self.actor.high.evaluate, ppo.make_optimizer(cfg.hl),
                      cfg.hl, entropy)

  @staticmethod
  def _with_normalizer(level: ppo.LevelState, samples: ppo.Samples) -> ppo.LevelState:
    normalizer = running_statistics.update(level.params.normalizer, samples.inp,
                                           weights=samples.weight)
    return level.replace(params=level.params.replace(normalizer=normalizer))

  def _metrics(self, blocks: Block, ll_terms: PPOTerms, hl_terms: PPOTerms,
               skipped: jax.Array) -> Metrics:
    s = blocks.ll
    valid = s.valid.astype(jnp.float32)
    n_valid = jnp.maximum(jnp.sum(valid), 1.0)
    ends = ((s.terminated | s.truncated) & jnp.isfinite(s.episode_return)).astype(jnp.float32)
    hl_r, _, _ = targets.hl_rewards(blocks)
    return Metrics(ll=ll_terms, hl=hl_terms, task_reward=jnp.sum(s.task_reward) / n_valid,
                   guide_reward=jnp.sum(s.guide_reward) / n_valid, hl_reward=jnp.mean(hl_r),
                   episodes=jnp.sum(ends),
                   return_sum=jnp.sum(jnp.where(ends > 0, s.episode_return, 0.0)),
                   success_sum=jnp.sum(ends * s.success),
                   unstable_resets=jnp.sum(s.unstable.astype(jnp.float32)),
                   skipped_updates=skipped)

  def evaluate(self, state: TrainState, key: jax.Array) -> EvalMetrics:
    """One greedy episode in each of `cfg.eval_envs` envs on the evaluation pool."""
    return self.evaluate_params(state.hl.params if state.hl is not None else None,
                                state.ll.params, key)

  def evaluate_params(self, hl: LevelParams | None, ll: LevelParams,
                      key: jax.Array) -> EvalMetrics:
    """`evaluate` for given parameters."""
    cfg = self.cfg
    carry = self.eval_rollout.start(hl, key, cfg.eval_envs, deterministic=True)
    _, blocks = self.eval_rollout.run(hl, ll, carry, cfg.eval_blocks, deterministic=True,
                                      restart=False)
    s = blocks.ll
    ran = s.valid[:, 0]
    n_ran = jnp.maximum(jnp.sum(ran, axis=0), 1)
    chosen = jax.nn.one_hot(blocks.decision.subgoal, N_SUBGOALS) * ran[..., None]
    x = jnp.where(s.valid, s.pos[..., 0], -jnp.inf)
    hl_in = blocks.decision.hl_in
    rule = jax.vmap(jax.vmap(lambda m, v: scripted.subgoal(m, v[:2], cfg.env)))(hl_in.minimap,
                                                                               hl_in.vec)
    agrees = (rule == blocks.decision.subgoal) & ran
    return EvalMetrics(episode_return=jnp.sum(s.task_reward, axis=(0, 1)),
                       success=jnp.any(s.success, axis=(0, 1)),
                       length=jnp.sum(s.valid, axis=(0, 1)),
                       x_reached=jnp.max(x, axis=(0, 1)),
                       subgoal_counts=(jnp.sum(chosen, axis=0) if self.actor.spec.hierarchical
                                       else jnp.zeros_like(chosen[0])),
                       guide_per_block=jnp.sum(s.guide_reward, axis=(0, 1)) / n_ran,
                       rule_blocks=(jnp.sum(agrees, axis=0) if self.actor.spec.hierarchical
                                    else jnp.zeros_like(n_ran)),
                       fell=ended_by_fall(s))


def fresh_params(actor: Actor, env: CorridorEnv,
                 key: jax.Array) -> tuple[LevelParams | None, LevelParams]:
  """Fresh HL (None for flat agents) and LL parameters of `actor` with empty normalisers,
  shaped by the observations of `env` (any env of the body: only its shapes are used)."""
  key_obs, key_hl, key_ll = jax.random.split(key, 3)
  obs = env.reset(key_obs).obs
  hl = actor.high.init(key_hl, networks.hl_input(obs)) if actor.spec.hierarchical else None
  ll = actor.low.init(key_ll, actor.ll_input(obs, jnp.zeros((), jnp.int32)))
  return hl, ll


def fresh_levels(cfg: TrainConfig, actor: Actor, env: CorridorEnv, key: jax.Array,
                 hl: LevelParams | None = None,
                 ll: LevelParams | None = None) -> tuple[ppo.LevelState | None, ppo.LevelState]:
  """Fresh level states (parameters, normalisers, optimiser states) of `actor` trained by
  `cfg`; `hl` / `ll` replace the fresh parameters and normalisers (for transfer); optimiser
  states always start fresh. Needs no rollout, so a checkpoint's structure
  (`hrljax.run.checkpoint.like`) is had without building a trainer.

  Raises:
    ValueError: when a hierarchical agent is given no HL parameters.
  """
  fresh_hl, fresh_ll = fresh_params(actor, env, key)
  hl = hl if hl is not None else fresh_hl
  ll = ll if ll is not None else fresh_ll
  if cfg.hierarchical and hl is None:
    raise ValueError("a hierarchical agent needs HL parameters")
  hl_state = (ppo.LevelState(params=hl, opt_state=ppo.make_optimizer(cfg.hl).init(hl.nets))
              if cfg.hierarchical else None)
  ll_state = ppo.LevelState(params=ll, opt_state=ppo.make_optimizer(cfg.ll).init(ll.nets))
  return _strong(hl_state), _strong(ll_state)


def make_train(cfg: TrainConfig, eval_layouts: str = "eval") -> Trainer:
  """Validates `cfg` (the env's config included, once) and builds its trainer: both envs
  compiled to MJX with their layout pools drawn, the actor, both rollouts. Evaluation plays
  on the `eval_layouts` pool: the held-out one, unless a caller (`hrljax.evaluate`) names
  another of `hrljax.envs.arena.SPLITS`.

  Raises:
    ValueError: on an invalid config, with a one-line message.
  """
  cfg.validate()
  walker = get_walker(cfg.body)
  # Every member's envs are stepped by one vmap: Warp physics sizes its shared contact pool so.
  size = cfg.population_size
  env = CorridorEnv(cfg.env, walker, "train", cfg.num_envs * size)
  eval_env = CorridorEnv(cfg.env, walker, eval_layouts, cfg.eval_envs * size)
  actor = make_actor(cfg, env.action_size)
  return Trainer(cfg=cfg, actor=actor,
                 rollout=Rollout(env, actor, cfg.guide_metric, cfg.guide_form),
                 eval_rollout=Rollout(eval_env, actor, cfg.guide_metric, cfg.guide_form))
