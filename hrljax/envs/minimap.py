"""The HL's minimap: a top-down binary grid of the walls and the walker, rasterised in jnp.

The static part (walls, end walls) is rasterised once per layout over the whole course, padded
by a window's length at both ends; each step only slices the window that moves with the walker
and stamps the walker's mark. Row 0 is the corridor's left edge (+y), column 0 the window's
back edge (smallest x). A cell is set when its square overlaps a wall.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from hrljax.envs.arena import Layout, wall_rects
from hrljax.envs.config import EnvConfig


def map_origin(cfg: EnvConfig) -> float:
  """x of the course map's first column's back edge, metres."""
  return cfg.arena.back_wall_x - cfg.minimap_length


def map_columns(cfg: EnvConfig) -> int:
  """Number of columns of the padded course map."""
  span = cfg.arena.course_length - cfg.arena.back_wall_x + 2.0 * cfg.minimap_length
  return int(math.ceil(span / cfg.minimap_cell))


def course_map(layout: Layout, cfg: EnvConfig) -> jax.Array:
  """Rasterises one layout over the padded course: (H, Wc) bool, H as in the minimap."""
  h, cell = cfg.minimap_shape[0], cfg.minimap_cell
  col = jnp.arange(map_columns(cfg))
  x0 = map_origin(cfg) + col * cell
  x1 = x0 + cell
  row = jnp.arange(h)
  y1 = cfg.arena.width / 2.0 - row * cell
  y0 = y1 - cell
  rects = wall_rects(layout, cfg.arena)
  in_x = (x0[None, :] < rects[:, 1:2]) & (x1[None, :] > rects[:, 0:1])  # (n, Wc)
  in_y = (y0[None, :] < rects[:, 3:4]) & (y1[None, :] > rects[:, 2:3])  # (n, H)
  walls = jnp.any(in_y[:, :, None] & in_x[:, None, :], axis=0)
  ends = (x0 < cfg.arena.back_wall_x) | (x1 > cfg.arena.course_length)
  return walls | ends[None, :]


def window_start(x: jax.Array, cfg: EnvConfig) -> jax.Array:
  """First course-map column of the window for a walker at `x`: () int32."""
  col = jnp.floor((x - map_origin(cfg)) / cfg.minimap_cell).astype(jnp.int32)
  return jnp.clip(col - cfg.minimap_back_cells, 0, map_columns(cfg) - cfg.minimap_shape[1])


def walker_cell(pos: jax.Array, cfg: EnvConfig) -> tuple[jax.Array, jax.Array]:
  """(row, column) of the walker's cell within its window; pos is (2,) metres."""
  h, _ = cfg.minimap_shape
  row = jnp.floor((cfg.arena.width / 2.0 - pos[1]) / cfg.minimap_cell).astype(jnp.int32)
  col = jnp.floor((pos[0] - map_origin(cfg)) / cfg.minimap_cell).astype(jnp.int32)
  return jnp.clip(row, 0, h - 1), col - window_start(pos[0], cfg)


def minimap(cmap: jax.Array, pos: jax.Array, cfg: EnvConfig) -> jax.Array:
  """The window around a walker at `pos` (2,) with its mark: (H, W) float32 in {0, 1}."""
  h, w = cfg.minimap_shape
  view = jax.lax.dynamic_slice(cmap, (0, window_start(pos[0], cfg)), (h, w))
  row, col = walker_cell(pos, cfg)
  r = cfg.minimap_mark_radius
  mark = ((jnp.abs(jnp.arange(h) - row) <= r)[:, None]
          & (jnp.abs(jnp.arange(w) - col) <= r)[None, :])
  return (view | mark).astype(jnp.float32)
