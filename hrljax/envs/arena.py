"""Wall layouts of the corridor: sampling them inside jit, and the pool reset draws from.

A layout is the x position, the side (+1: jutting from the left wall at +y, -1: from the right)
and the width coverage of every jutting wall. Walls are fixed-size mocap boxes; a smaller
coverage slides the box further into its side wall, so one compiled model serves every layout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from hrljax.envs.config import ArenaConfig


@struct.dataclass
class Layout:
  """One wall layout; arrays carry a leading pool axis when batched.

  Attributes:
    wall_x: (n_walls,) x of each wall's centre line, metres, increasing.
    side: (n_walls,) +1 for a wall jutting from the left (+y) side, -1 from the right.
    coverage: (n_walls,) fraction of the corridor width each wall blocks.
  """

  wall_x: jax.Array
  side: jax.Array
  coverage: jax.Array


def sample_layout(key: jax.Array, cfg: ArenaConfig) -> Layout:
  """Draws one layout: alternating sides, gaps and coverages uniform in their ranges."""
  key_side, key_first, key_gap, key_cov = jax.random.split(key, 4)
  n = cfg.n_walls
  first = jax.random.uniform(key_first, (1,), minval=cfg.first_wall_gap_range[0],
                             maxval=cfg.first_wall_gap_range[1])
  gaps = jax.random.uniform(key_gap, (n - 1,), minval=cfg.spacing_range[0],
                            maxval=cfg.spacing_range[1])
  side0 = jnp.where(jax.random.bernoulli(key_side), 1.0, -1.0)
  side = side0 * (-1.0) ** jnp.arange(n)
  coverage = jax.random.uniform(key_cov, (n,), minval=cfg.coverage_range[0],
                                maxval=cfg.coverage_range[1])
  return Layout(wall_x=jnp.cumsum(jnp.concatenate([first, gaps])), side=side,
                coverage=coverage)


def fixed_layout(cfg: ArenaConfig) -> Layout:
  """The debugging layout: every gap and coverage at the middle of its range, first wall left."""
  n = cfg.n_walls
  first = sum(cfg.first_wall_gap_range) / 2.0
  gap = sum(cfg.spacing_range) / 2.0
  return Layout(wall_x=first + gap * jnp.arange(n, dtype=jnp.float32),
                side=(-1.0) ** jnp.arange(n, dtype=jnp.float32),
                coverage=jnp.full((n,), sum(cfg.coverage_range) / 2.0))


def wall_centres(layout: Layout, cfg: ArenaConfig) -> jax.Array:
  """Centres of the fixed-size wall boxes for `layout`: (n_walls, 3), metres.

  A wall on side s covers y from s * (width/2 - coverage * width) towards its side wall; the
  box, `cfg.wall_length` long, reaches past the side wall's inner face by what is left over.
  """
  inner = layout.side * (cfg.width / 2.0 - layout.coverage * cfg.width)
  y = inner + layout.side * cfg.wall_length / 2.0
  z = jnp.full_like(y, cfg.wall_height / 2.0)
  return jnp.stack([layout.wall_x, y, z], axis=-1)


def wall_rects(layout: Layout, cfg: ArenaConfig) -> jax.Array:
  """The part of each wall inside the corridor, as (n_walls, 4) rows [x0, x1, y0, y1]."""
  half_w, half_t = cfg.width / 2.0, cfg.wall_thickness / 2.0
  inner = layout.side * (half_w - layout.coverage * cfg.width)
  outer = layout.side * half_w
  return jnp.stack([layout.wall_x - half_t, layout.wall_x + half_t,
                    jnp.minimum(inner, outer), jnp.maximum(inner, outer)], axis=-1)


SPLITS = ("train", "eval", "fresh")
"""The layout pools: training's, the held-out one training evaluates on, and a third that no
run ever sees while it trains (`hrljax.evaluate`); each from its own key stream."""


def pool_keys(cfg: ArenaConfig, split: str) -> jax.Array:
  """Keys of the `split` pool (one of `SPLITS`): `train_pool_size` for 'train',
  `eval_pool_size` for the others; the three come from disjoint key streams."""
  stream = SPLITS.index(split)
  size = cfg.train_pool_size if split == "train" else cfg.eval_pool_size
  return jax.random.split(jax.random.fold_in(jax.random.PRNGKey(cfg.layout_seed), stream), size)


def make_layouts(cfg: ArenaConfig, split: str) -> Layout:
  """All layouts of a pool, batched along axis 0 (one entry in fixed-layout mode)."""
  if cfg.layout == "fixed":
    return jax.tree.map(lambda x: x[None], fixed_layout(cfg))
  return jax.jit(jax.vmap(lambda key: sample_layout(key, cfg)))(pool_keys(cfg, split))
