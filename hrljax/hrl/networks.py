"""The two controllers' networks (flax.linen), their inputs, and their action distributions.

- HL: a small patch CNN over the minimap joined with global position and heading; outputs logits of
  the `N_SUBGOALS` subgoals (policy) or a scalar (value b^H(o^H)). Never sees the body.
- LL: a two-stream network, one stream for the rays and one for proprioception with global
  position, heading and the subgoal; outputs the parameters of a tanh-Gaussian over the body's
  actions (policy) or a scalar (value b^L(o^L, g)). The flat-minimap baseline adds a third,
  CNN stream over the minimap.

Observations are normalised by running statistics (brax's `running_statistics`) before the
networks see them; the minimap is binary and left as it is.
"""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from brax.training import distribution
from flax import struct

from hrljax.envs.corridor import Obs


@struct.dataclass
class HLInput:
  """What the HL sees (one env; a batch adds leading axes).

  Attributes:
    minimap: (H, W) binary top-down window.
    vec: (4,) global x, y, cos(heading), sin(heading), before normalisation.
  """

  minimap: jax.Array
  vec: jax.Array


@struct.dataclass
class LLInput:
  """What the LL (or a flat policy) sees.

  Attributes:
    rays: (n_rays,) ray distances, before normalisation.
    body: (P + 4,) proprioception, global x, y, cos and sin of heading, before normalisation.
    goal: (SUBGOAL_FEATURES,) the subgoal as `guiding.subgoal_features` (zeros for flat agents).
    minimap: (H, W) the minimap for the flat-minimap baseline, else a (1, 1) zero placeholder.
  """

  rays: jax.Array
  body: jax.Array
  goal: jax.Array
  minimap: jax.Array


def _pose(obs: Obs) -> jax.Array:
  return jnp.concatenate([obs.pos, jnp.stack([jnp.cos(obs.heading), jnp.sin(obs.heading)])])


def hl_input(obs: Obs) -> HLInput:
  """The HL's view of one env's observation."""
  return HLInput(minimap=obs.minimap, vec=_pose(obs))


def ll_input(obs: Obs, goal: jax.Array, with_minimap: bool) -> LLInput:
  """The LL's view of one env's observation with subgoal features `goal`."""
  return LLInput(rays=obs.rays, body=jnp.concatenate([obs.proprio, _pose(obs)]), goal=goal,
                 minimap=obs.minimap if with_minimap else jnp.zeros((1, 1), jnp.float32))


class MLP(nn.Module):
  """Dense layers with swish activations after each."""

  widths: Sequence[int]

  @nn.compact
  def __call__(self, x: jax.Array) -> jax.Array:
    for w in self.widths:
      x = nn.swish(nn.Dense(w)(x))
    return x


class MinimapCNN(nn.Module):
  """Convolutions whose kernel equals their stride over a (..., H, W) binary map, flattened.

  A kernel-equals-stride convolution is a reshape into patches and one matrix product, which
  XLA runs fast on CPU and GPU alike (XLA's CPU gradient of a general strided convolution is
  slow enough to dominate a training step here).
  """

  features: Sequence[int]
  patches: Sequence[int]

  @nn.compact
  def __call__(self, minimap: jax.Array) -> jax.Array:
    x = minimap[..., None]
    for f, p in zip(self.features, self.patches):
      *batch, h, w, c = x.shape
      x = x.reshape(*batch, h // p, p, w // p, p, c)
      x = jnp.swapaxes(x, -4, -3).reshape(*batch, h // p, w // p, p * p * c)
      x = nn.swish(nn.Dense(f)(x))
    return x.reshape(x.shape[:-3] + (-1,))


class HLNet(nn.Module):
  """HL policy or value network: CNN(minimap) ++ MLP(pose) -> MLP -> `out_size`."""

  conv_features: Sequence[int]
  conv_patches: Sequence[int]
  hidden: Sequence[int]
  out_size: int

  @nn.compact
  def __call__(self, x: HLInput) -> jax.Array:
    h = jnp.concatenate([MinimapCNN(self.conv_features, self.conv_patches)(x.minimap), x.vec],
                        axis=-1)
    return nn.Dense(self.out_size)(MLP(self.hidden)(h))


class LLNet(nn.Module):
  """LL policy or value network: MLP(rays) ++ MLP(body, goal) [++ CNN(minimap)] -> `out_size`."""

  ray_hidden: Sequence[int]
  body_hidden: Sequence[int]
  head_hidden: Sequence[int]
  out_size: int
  conv_features: Sequence[int] = ()
  conv_patches: Sequence[int] = ()

  @nn.compact
  def __call__(self, x: LLInput) -> jax.Array:
    streams = [MLP(self.ray_hidden)(x.rays),
               MLP(self.body_hidden)(jnp.concatenate([x.body, x.goal], axis=-1))]
    if self.conv_features:
      streams.append(MinimapCNN(self.conv_features, self.conv_patches)(x.minimap))
    return nn.Dense(self.out_size)(MLP(self.head_hidden)(jnp.concatenate(streams, axis=-1)))


def action_distribution(action_size: int) -> distribution.NormalTanhDistribution:
  """The LL's tanh-Gaussian over actions in [-1, 1] (brax's, sampled pre-tanh)."""
  return distribution.NormalTanhDistribution(event_size=action_size)


def categorical_sample(logits: jax.Array, key: jax.Array) -> jax.Array:
  """A subgoal index drawn from `logits` (..., N): (...) int32."""
  return jax.random.categorical(key, logits).astype(jnp.int32)


def categorical_log_prob(logits: jax.Array, choice: jax.Array) -> jax.Array:
  """log pi(choice) under `logits` (..., N): (...)."""
  logp = jax.nn.log_softmax(logits)
  return jnp.take_along_axis(logp, choice[..., None], axis=-1)[..., 0]


def categorical_entropy(logits: jax.Array) -> jax.Array:
  """Entropy of `logits` (..., N): (...)."""
  logp = jax.nn.log_softmax(logits)
  return -jnp.sum(jnp.exp(logp) * logp, axis=-1)
