"""Frozen configuration of the hierarchical agent and its training.

The CLI (`python -m hrljax.train --help`) is generated from these dataclasses by tyro, so every
field here is a flag and this file is the one source of truth for defaults.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Literal

from hrljax.envs.config import EnvConfig, check_choices, check_range

Agent = Literal["hrl", "flat", "flat-minimap", "hrl-noguide", "hrl-scripted"]
"""`hrl`: the paper's system. `flat`: a two-stream network like the LL trained on the task
reward. `flat-minimap`: the same with the minimap as an extra input. `hrl-noguide`: the
hierarchy with the LL trained on the task reward instead of the guiding reward.
`hrl-scripted`: the hierarchy with a hand-written HL that steers to the next wall's gap from
the HL's own inputs (`hrljax.hrl.scripted`), never trained: an HL known to navigate, for the
LL to learn under."""

AGENTS: tuple[str, ...] = typing.get_args(Agent)

GuideMetric = Literal["projection", "cosine", "euclidean"]
"""The guiding reward's quasi-metric (appendix D; `hrljax.hrl.guiding`)."""

GuideForm = Literal["average", "progress"]
"""How the guiding reward is spread over a block's steps (`hrljax.hrl.guiding.step_reward`):
'average' is Eq. (1), each step paid the displacement since the block's start over k;
'progress' pays each step its own progress, so that a block's rewards add up to its
displacement along the subgoal."""

LLDiscountMode = Literal["constant", "block"]
"""'constant': the LL's discount runs over the whole episode (one ongoing task); 'block':
gamma = 0 at each subgoal boundary (every subgoal an independent task)."""

LLGoal = Literal["terminal", "bootstrap"]
"""What the LL's targets make of an episode that ends at the goal: 'terminal' ends its return
there, as at a fall; 'bootstrap' carries on from the value of the last observation, as at the
time limit. The LL's own task, following subgoals, does not end at the goal line; ended there,
its return loses every later guiding reward, which an LL with the discount over the whole
episode learns to keep by stopping short of the line."""

LLReward = Literal["guide", "task"]
"""What the LL (or a flat policy) is trained on: the guiding reward or the task reward."""


@dataclasses.dataclass(frozen=True)
class AgentSpec:
  """What an agent name means, decoded once (`AGENT_SPECS`).

  Attributes:
    hierarchical: an HL picks a subgoal every k steps (else a flat policy acts alone).
    ll_reward: what the LL (or the flat policy) is trained on.
    ll_minimap: the LL's network also sees the minimap.
    hl_scripted: the HL's subgoals come from `hrljax.hrl.scripted` (its network is kept, never
      trained nor used to act).
  """

  hierarchical: bool
  ll_reward: LLReward
  ll_minimap: bool = False
  hl_scripted: bool = False


AGENT_SPECS: dict[str, AgentSpec] = {
    "hrl": AgentSpec(hierarchical=True, ll_reward="guide"),
    "flat": AgentSpec(hierarchical=False, ll_reward="task"),
    "flat-minimap": AgentSpec(hierarchical=False, ll_reward="task", ll_minimap=True),
    "hrl-noguide": AgentSpec(hierarchical=True, ll_reward="task"),
    "hrl-scripted": AgentSpec(hierarchical=True, ll_reward="guide", hl_scripted=True),
}
assert tuple(AGENT_SPECS) == AGENTS

N_SUBGOALS = 8
"""The eight (inter-)cardinal subgoal directions; subgoal j points at angle j * 45 degrees."""


@dataclasses.dataclass(frozen=True)
class PPOConfig:
  """PPO hyper-parameters of one level.

  Attributes:
    learning_rate: Adam step size.
    discount: gamma; for the HL it is applied once per subgoal block of k steps.
    gae_lambda: GAE's lambda.
    clip_eps: the surrogate's ratio clip.
    entropy_cost: weight of the entropy bonus (at the level's first update when
      `entropy_cost_final` is set).
    entropy_cost_final: None keeps `entropy_cost` throughout; a value makes the weight fall
      (or rise) linearly from `entropy_cost` at the level's first trained update to this at
      the run's last (`hrljax.hrl.ppo.entropy_cost`): explore early, commit late.
    entropy_floor: None: no floor; nats: a minibatch whose mean policy entropy is below it adds
      `entropy_floor_cost` x the shortfall squared to the loss (`hrljax.hrl.losses.ppo_loss`),
      so a policy that settles faster than its entropy bonus can hold it (the ant's HL from
      scratch: 1.8 to 0.3 nats in 50 updates) is pushed back up, the harder the further below
      the floor, and left alone above it.
    entropy_floor_cost: the weight of that squared shortfall (10: a toy policy whose every
      advantage favours one action holds 0.94 nats under a floor of 1, `tests/hrl/test_ppo.py`).
    value_cost: weight of the value loss.
    num_minibatches: minibatches per epoch over the rollout's samples.
    update_epochs: passes over the rollout per update.
    max_grad_norm: global gradient-norm clip.
    reward_scale: rewards are multiplied by this before GAE.
    normalize_advantage: standardise advantages per minibatch.
  """

  learning_rate: float = 3e-4
  discount: float = 0.99
  gae_lambda: float = 0.95
  clip_eps: float = 0.2
  entropy_cost: float = 1e-3
  entropy_cost_final: float | None = None
  entropy_floor: float | None = None
  entropy_floor_cost: float = 10.0
  value_cost: float = 0.5
  num_minibatches: int = 8
  update_epochs: int = 4
  max_grad_norm: float = 1.0
  reward_scale: float = 1.0
  normalize_advantage: bool = True

  def validate(self, prefix: str = "") -> None:
    """Raises ValueError with a one-line message naming the field (after `prefix`) that is out
    of its range."""
    for name in ("learning_rate", "clip_eps", "max_grad_norm", "reward_scale"):
      check_range(prefix + name, getattr(self, name), 0.0, low_open=True)
    check_range(prefix + "discount", self.discount, 0.0, 1.0, low_open=True)
    check_range(prefix + "gae_lambda", self.gae_lambda, 0.0, 1.0)
    for name in ("entropy_cost", "value_cost", "entropy_floor_cost"):
      check_range(prefix + name, getattr(self, name), 0.0)
    if self.entropy_floor is not None:
      check_range(prefix + "entropy_floor", self.entropy_floor, 0.0)
    if self.entropy_cost_final is not None:
      check_range(prefix + "entropy_cost_final", self.entropy_cost_final, 0.0)
    for name in ("num_minibatches", "update_epochs"):
      check_range(prefix + name, getattr(self, name), 1)


@dataclasses.dataclass(frozen=True)
class NetConfig:
  """Network sizes.

  Attributes:
    ray_hidden: layer widths of the LL's ray stream.
    body_hidden: layer widths of the LL's proprioception stream.
    head_hidden: layer widths after the LL's two streams are joined.
    conv_features: channels of the minimap CNN's layers.
    conv_patches: kernel size (= stride) of each CNN layer; their product must divide both
      sides of the minimap.
    hl_hidden: layer widths of the HL's MLP after the CNN.
  """

  ray_hidden: tuple[int, ...] = (64, 64)
  body_hidden: tuple[int, ...] = (128,)
  head_hidden: tuple[int, ...] = (256, 256)
  conv_features: tuple[int, ...] = (16, 32)
  conv_patches: tuple[int, ...] = (4, 2)
  hl_hidden: tuple[int, ...] = (256,)

  def validate(self, prefix: str = "") -> None:
    """Raises ValueError with a one-line message naming the field (after `prefix`) that holds a
    width, channel count or patch size below 1."""
    for field in dataclasses.fields(self):
      sizes = getattr(self, field.name)
      if any(n < 1 for n in sizes):
        raise ValueError(f"{prefix}{field.name} must hold sizes of at least 1, got {sizes}")
    if len(self.conv_patches) != len(self.conv_features):
      raise ValueError(f"{prefix}conv_patches and {prefix}conv_features must have the same "
                       f"length")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """One training run.

  Attributes:
    body: the walker (see `hrljax.envs.BODIES`).
    agent: one of `AGENTS`.
    env: the environment, arena included (the CLI's `--arena` picks its preset).
    seed: seeds parameters, env keys and layouts drawn (a population of one).
    seeds: a population: one member per seed, trained side by side in one jitted step
      (empty: the population of one `seed`).
    total_steps: env steps (control steps over all envs) to train for.
    num_envs: parallel envs.
    k: LL steps per HL decision.
    blocks_per_rollout: HL decisions per env per update; the rollout is k times as many steps.
    guide_metric: the guiding reward's quasi-metric (appendix D).
    guide_form: how the guiding reward is spread over a block's steps (`GuideForm`).
    ll_discount_mode: 'constant' (one ongoing task) or 'block' (gamma = 0 at each subgoal
      boundary: every subgoal an independent task).
    ll_boundary_discount: in 'block' mode, the factor on the LL's gamma across a subgoal
      boundary (the paper's time-varying discount): 0 cuts, 1 is 'constant', between them a
      soft cut under which what follows the block still counts a little.
    ll_goal: what the LL's targets make of an episode ending at the goal (`LLGoal`).
    hl_goal_reward: added to the HL's reward for the block in which the episode reaches the
      goal: the task reward (x velocity, the paper's) pays for running on, not for the line,
      so an HL may park its walker just short of it.
    ll_fall_reward: added to the LL's reward on a step that ends its episode without success
      (the ant falls; the ball never does); negative: falling costs the LL, which the cut
      discount of 'block' mode otherwise makes free after the block.
    freeze_hl: do not update the HL (nor its observation normaliser).
    freeze_ll: do not update the LL (nor its observation normaliser).
    hl_warmup_steps: env steps at the start during which the HL is not updated: its nearly
      uniform initial policy hands the LL every subgoal direction, so the LL learns to follow
      them before the HL starts relying on it.
    hl: PPO settings of the HL.
    ll: PPO settings of the LL.
    net: network sizes.
    eval_every: updates between evaluations on held-out layouts.
    eval_envs: envs of an evaluation; each runs one episode of at most `env.time_limit` steps.
    checkpoint_every: updates between checkpoints.
  """

  body: str = "ball"
  agent: Agent = "hrl"
  env: EnvConfig = EnvConfig()
  seed: int = 0
  seeds: tuple[int, ...] = ()
  total_steps: int = 2_000_000
  num_envs: int = 64
  k: int = 10
  blocks_per_rollout: int = 4
  guide_metric: GuideMetric = "projection"
  guide_form: GuideForm = "average"
  ll_discount_mode: LLDiscountMode = "constant"
  ll_boundary_discount: float = 0.0
  ll_goal: LLGoal = "terminal"
  hl_goal_reward: float = 0.0
  ll_fall_reward: float = 0.0
  freeze_hl: bool = False
  freeze_ll: bool = False
  hl_warmup_steps: int = 0
  hl: PPOConfig = PPOConfig(discount=0.97, entropy_cost=1e-2, num_minibatches=4)
  ll: PPOConfig = PPOConfig()
  net: NetConfig = NetConfig()
  eval_every: int = 20
  eval_envs: int = 32
  checkpoint_every: int = 50

  @property
  def member_seeds(self) -> tuple[int, ...]:
    """The seed of each population member."""
    return self.seeds or (self.seed,)

  @property
  def population_size(self) -> int:
    """Members trained side by side."""
    return len(self.member_seeds)

  @property
  def unroll_length(self) -> int:
    """LL steps per env per update."""
    return self.k * self.blocks_per_rollout

  @property
  def steps_per_update(self) -> int:
    """Env steps consumed by one update, over all envs."""
    return self.num_envs * self.unroll_length

  @property
  def num_updates(self) -> int:
    """Updates needed to reach `total_steps` (at least one)."""
    return max(1, -(-self.total_steps // self.steps_per_update))

  @property
  def hl_warmup_updates(self) -> int:
    """Updates during which the HL is held at its initial parameters."""
    return -(-self.hl_warmup_steps // self.steps_per_update)

  @property
  def agent_spec(self) -> AgentSpec:
    """What `agent` means: whether it has an HL, what its LL is trained on, what it sees."""
    return AGENT_SPECS[self.agent]

  @property
  def hierarchical(self) -> bool:
    """Whether the agent has an HL (else it is a flat baseline)."""
    return self.agent_spec.hierarchical

  @property
  def eval_blocks(self) -> int:
    """HL blocks of an evaluation episode: enough k-step blocks to cover the time limit."""
    return -(-self.env.time_limit // self.k)

  def validate(self) -> None:
    """Raises ValueError with a one-line message on an inconsistent config."""
    from hrljax.envs import BODIES
    if self.body not in BODIES:
      raise ValueError(f"unknown body {self.body!r}; valid bodies: {', '.join(BODIES)}")
    if self.agent not in AGENTS:
      raise ValueError(f"unknown agent {self.agent!r}; valid agents: {', '.join(AGENTS)}")
    check_choices(self)
    if len(set(self.member_seeds)) != len(self.member_seeds):
      raise ValueError(f"seeds repeat: {' '.join(map(str, self.seeds))}; members of one "
                       f"population need distinct seeds")
    check_range("ll_boundary_discount", self.ll_boundary_discount, 0.0, 1.0)
    check_range("ll_fall_reward", self.ll_fall_reward)
    if self.ll_boundary_discount and self.ll_discount_mode != "block":
      raise ValueError(f"ll_boundary_discount={self.ll_boundary_discount:g} acts in "
                       f"ll_discount_mode 'block' only (got {self.ll_discount_mode!r})")
    if self.ll_goal == "bootstrap" and self.agent_spec.ll_reward != "guide":
      raise ValueError(f"ll_goal 'bootstrap' is for an LL trained on the guiding reward; the "
                       f"{self.agent!r} agent's is trained on the task reward, whose task ends "
                       f"at the goal")
    check_range("hl_goal_reward", self.hl_goal_reward)
    if self.hl_goal_reward and (not self.hierarchical or self.agent_spec.hl_scripted):
      raise ValueError(f"hl_goal_reward={self.hl_goal_reward:g} is paid to a trained HL; the "
                       f"{self.agent!r} agent has none")
    if self.hl_warmup_steps < 0:
      raise ValueError(f"hl_warmup_steps must be >= 0, got {self.hl_warmup_steps}")
    for name in ("num_envs", "k", "blocks_per_rollout", "total_steps", "eval_envs",
                 "eval_every", "checkpoint_every"):
      if getattr(self, name) < 1:
        raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
    for level in ("hl", "ll"):
      p = getattr(self, level)
      p.validate(f"{level}.")
      samples = self.num_envs * (self.blocks_per_rollout if level == "hl" else self.unroll_length)
      if samples % p.num_minibatches:
        raise ValueError(f"{level}.num_minibatches={p.num_minibatches} does not divide the "
                         f"{samples} {level.upper()} samples of a rollout")
    self.env.validate("env.")
    self.net.validate("net.")
    scale = 1
    for p in self.net.conv_patches:
      scale *= p
    if any(side % scale for side in self.env.minimap_shape):
      raise ValueError(f"the product of net.conv_patches ({scale}) must divide both sides of the "
                       f"minimap {self.env.minimap_shape}")
