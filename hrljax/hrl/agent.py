"""The two levels' networks bound to their sizes: acting, evaluating actions, values.

Every function takes one level's `LevelParams` (policy and value parameters with the level's
observation normaliser) and network inputs with any leading batch axes. How one env acts with
both levels (which input each level gets, when the HL decides) is `hrljax.hrl.acting`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from flax import struct

from hrljax.hrl import guiding, networks
from hrljax.hrl.config import N_SUBGOALS, NetConfig

NORM_CLIP = 10.0
"""Normalised observations are clipped to +-NORM_CLIP."""


@struct.dataclass
class Nets:
  """The trainable parameters of one level.

  Attributes:
    policy: parameters of the policy network.
    value: parameters of the value network.
  """

  policy: Any
  value: Any


@struct.dataclass
class LevelParams:
  """What one level needs to act.

  Attributes:
    nets: the policy and value parameters.
    normalizer: running mean/std of the level's inputs (brax `RunningStatisticsState`).
  """

  nets: Nets
  normalizer: running_statistics.RunningStatisticsState


def _norm(x: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
  return jnp.clip((x - mean) / std, -NORM_CLIP, NORM_CLIP)


@dataclasses.dataclass(frozen=True)
class HighLevel:
  """The HL: a categorical policy over subgoals from the minimap, position and heading.

  Attributes:
    net: the network sizes (the HL reads its CNN's and MLP's).
  """

  net: NetConfig

  @property
  def policy_net(self) -> networks.HLNet:
    n = self.net
    return networks.HLNet(n.conv_features, n.conv_patches, n.hl_hidden, N_SUBGOALS)

  @property
  def value_net(self) -> networks.HLNet:
    n = self.net
    return networks.HLNet(n.conv_features, n.conv_patches, n.hl_hidden, 1)

  def init(self, key: jax.Array, example: networks.HLInput) -> LevelParams:
    """Fresh parameters and normaliser for inputs shaped like `example` (unbatched)."""
    key_pi, key_v = jax.random.split(key)
    return LevelParams(nets=Nets(policy=self.policy_net.init(key_pi, example),
                                 value=self.value_net.init(key_v, example)),
                       normalizer=running_statistics.init_state(example))

  def normalize(self, p: LevelParams, x: networks.HLInput) -> networks.HLInput:
    return x.replace(vec=_norm(x.vec, p.normalizer.mean.vec, p.normalizer.std.vec))

  def logits(self, p: LevelParams, x: networks.HLInput) -> jax.Array:
    return self.policy_net.apply(p.nets.policy, self.normalize(p, x))

  def value(self, p: LevelParams, x: networks.HLInput) -> jax.Array:
    return self.value_net.apply(p.nets.value, self.normalize(p, x))[..., 0]

  def act(self, p: LevelParams, x: networks.HLInput, key: jax.Array,
          deterministic: bool = False) -> tuple[jax.Array, jax.Array, jax.Array]:
    """A subgoal for each input, with its log-probability and the value: all (...)."""
    logits = self.logits(p, x)
    choice = (jnp.argmax(logits, -1).astype(jnp.int32) if deterministic
              else networks.categorical_sample(logits, key))
    return choice, networks.categorical_log_prob(logits, choice), self.value(p, x)

  def evaluate(self, nets: Nets, normalizer: Any, x: networks.HLInput, choice: jax.Array,
               key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """log pi(choice), entropy and value under `nets`: all (...)."""
    del key
    lp = LevelParams(nets=nets, normalizer=normalizer)
    logits = self.logits(lp, x)
    return (networks.categorical_log_prob(logits, choice), networks.categorical_entropy(logits),
            self.value(lp, x))


@dataclasses.dataclass(frozen=True)
class LowLevel:
  """The LL (or a flat policy): a tanh-Gaussian over the body's actions.

  Attributes:
    net: the network sizes (the LL reads its streams' and head's, and the CNN's when it sees
      the minimap).
    action_size: the body's number of actuators.
    with_minimap: the network also sees the minimap (`AgentSpec.ll_minimap`).
  """

  net: NetConfig
  action_size: int
  with_minimap: bool = False

  def _net(self, out: int) -> networks.LLNet:
    n = self.net
    return networks.LLNet(n.ray_hidden, n.body_hidden, n.head_hidden, out,
                          n.conv_features if self.with_minimap else (),
                          n.conv_patches)

  @property
  def dist(self):
    return networks.action_distribution(self.action_size)

  def init(self, key: jax.Array, example: networks.LLInput) -> LevelParams:
    """Fresh parameters and normaliser for inputs shaped like `example` (unbatched)."""
    key_pi, key_v = jax.random.split(key)
    return LevelParams(nets=Nets(policy=self._net(self.dist.param_size).init(key_pi, example),
                                 value=self._net(1).init(key_v, example)),
                       normalizer=running_statistics.init_state(example))

  def input(self, obs, subgoal: jax.Array | None) -> networks.LLInput:
    """The LL input of one env's observation; `subgoal` None for flat agents."""
    goal = (jnp.zeros((guiding.SUBGOAL_FEATURES,)) if subgoal is None
            else guiding.subgoal_features(subgoal, obs.heading))
    return networks.ll_input(obs, goal, self.with_minimap)

  def normalize(self, p: LevelParams, x: networks.LLInput) -> networks.LLInput:
    m, s = p.normalizer.mean, p.normalizer.std
    return x.replace(rays=_norm(x.rays, m.rays, s.rays), body=_norm(x.body, m.body, s.body))

  def value(self, p: LevelParams, x: networks.LLInput) -> jax.Array:
    return self._net(1).apply(p.nets.value, self.normalize(p, x))[..., 0]

  def act(self, p: LevelParams, x: networks.LLInput, key: jax.Array,
          deterministic: bool = False) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Pre-tanh action, action in [-1, 1], log-probability and value for each input."""
    params = self._net(self.dist.param_size).apply(p.nets.policy, self.normalize(p, x))
    raw = (self.dist.create_dist(params).loc if deterministic
           else self.dist.sample_no_postprocessing(params, key))
    return raw, self.dist.postprocess(raw), self.dist.log_prob(params, raw), self.value(p, x)

  def evaluate(self, nets: Nets, normalizer: Any, x: networks.LLInput, raw: jax.Array,
               key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """log pi(raw), entropy estimate and value under `nets`: all (...)."""
    lp = LevelParams(nets=nets, normalizer=normalizer)
    params = self._net(self.dist.param_size).apply(nets.policy, self.normalize(lp, x))
    return (self.dist.log_prob(params, raw), self.dist.entropy(params, key), self.value(lp, x))
