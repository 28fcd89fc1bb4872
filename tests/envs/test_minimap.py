"""The minimap against a naive numpy rasteriser written from the documented conventions.

Conventions (hrljax/envs/minimap.py, config.py): the window is `minimap_shape` = (H, W) cells of
`minimap_cell` metres; row 0 is the corridor's left edge (y = +width/2), rows run towards -y;
column 0 is the window's back edge (smallest x). Cells lie on a world-fixed grid whose edges
sit at back_wall_x + k * cell; the window slides along x only, by whole cells, so that the
walker's cell is column `minimap_back_cells` = round(W * minimap_back_fraction), a quarter of
the way from the back edge. A cell is set when its open square overlaps a jutting wall or lies
(partly) beyond the back or end wall; the walker's mark sets the (2r+1) x (2r+1) cells centred
on its cell, r = `minimap_mark_radius`.
"""

from __future__ import annotations

import functools
import math

import jax
import mujoco
import numpy as np
import pytest

from hrljax.envs import BODIES, arena, make_config, minimap
from .rollouts import N_ENVS

EPS = 1e-5
"""Float32 slack, metres: cells whose set/unset decision rests on a comparison this close to
equality may differ between float32 (env) and float64 (here) and are not compared."""


def naive_rects(layout: arena.Layout, index: int, cfg) -> np.ndarray:
  """(n_walls, 4) rows [x0, x1, y0, y1] in float64 of the corridor part of each jutting wall of
  pool entry `index`: thickness centred on wall_x; side s covers y from s * (w/2 - coverage * w)
  to its side wall at s * w/2 (arena.py's Layout and wall_centres docstrings)."""
  a = cfg.arena
  rects = []
  for x, s, cov in zip(*(np.asarray(f[index], np.float64)
                         for f in (layout.wall_x, layout.side, layout.coverage))):
    inner, outer = s * (a.width / 2.0 - cov * a.width), s * a.width / 2.0
    rects.append([x - a.wall_thickness / 2.0, x + a.wall_thickness / 2.0,
                  min(inner, outer), max(inner, outer)])
  return np.array(rects)


def walker_cell(pos: np.ndarray, cfg) -> tuple[int, int]:
  """(row in the window, world-grid column index k) of the cell holding `pos` (2,)."""
  row = math.floor((cfg.arena.width / 2.0 - pos[1]) / cfg.minimap_cell)
  col = math.floor((pos[0] - cfg.arena.back_wall_x) / cfg.minimap_cell)
  return min(max(row, 0), cfg.minimap_shape[0] - 1), col


def rasterise(rects: np.ndarray, pos: np.ndarray, cfg, slack: float = 0.0) -> np.ndarray:
  """The naive minimap of a walker at `pos` (2,) among `rects`: (H, W) bool.

  `slack` grows every jutting wall by that many metres (negative: shrinks it), so that
  `rasterise(.., +EPS) & ~rasterise(.., -EPS)` marks the cells too close to call. The end walls
  and side walls lie on cell edges (whole multiples of the cell from back_wall_x and from the
  width's edges), where float32 is exact, so they take no slack.
  """
  h, w = cfg.minimap_shape
  cell, half = cfg.minimap_cell, cfg.arena.width / 2.0
  row_w, col_w = walker_cell(pos, cfg)
  first = col_w - cfg.minimap_back_cells  # world-grid column of window column 0
  y1 = half - np.arange(h)[:, None] * cell  # (H, 1) top edge of each row
  y0 = y1 - cell
  x0 = cfg.arena.back_wall_x + (first + np.arange(w)[None, :]) * cell  # (1, W) back edges
  x1 = x0 + cell
  img = (x0 < cfg.arena.back_wall_x) | (x1 > cfg.arena.course_length)  # on cell edges: exact
  img = np.broadcast_to(img, (h, w)).copy()
  for rx0, rx1, ry0, ry1 in rects:
    img |= (x0 < rx1 + slack) & (x1 > rx0 - slack) & (y0 < ry1 + slack) & (y1 > ry0 - slack)
  r = cfg.minimap_mark_radius
  img[max(row_w - r, 0):row_w + r + 1,
      cfg.minimap_back_cells - r:cfg.minimap_back_cells + r + 1] = True
  return img


def near_cell_edge(pos: np.ndarray, cfg) -> bool:
  """Whether `pos` lies within EPS of a cell edge, where its cell is too close to call."""
  fx = (pos[0] - cfg.arena.back_wall_x) / cfg.minimap_cell
  fy = (cfg.arena.width / 2.0 - pos[1]) / cfg.minimap_cell
  return any(abs(f - round(f)) < EPS / cfg.minimap_cell for f in (fx, fy))


def assert_matches_naive(maps: np.ndarray, positions: np.ndarray, layout_ids: np.ndarray,
                         pool: arena.Layout, cfg) -> int:
  """Asserts every map (N, H, W) equals the naive rasteriser outside too-close cells (and maps
  of a walker too close to a cell edge); returns the number of cells left out."""
  left_out = 0
  for img, pos, index in zip(maps, positions, layout_ids):
    pos = np.asarray(pos, np.float64)
    if near_cell_edge(pos, cfg):  # the whole window may sit one cell off: none is sure
      left_out += img.size
      continue
    rects = naive_rects(pool, int(index), cfg)
    grown, shrunk = rasterise(rects, pos, cfg, EPS), rasterise(rects, pos, cfg, -EPS)
    sure = grown == shrunk
    left_out += int((~sure).sum())
    assert img.dtype == np.float32 and set(np.unique(img)) <= {0.0, 1.0}
    np.testing.assert_array_equal(img.astype(bool)[sure], grown[sure],
                                  err_msg=f"walker at {pos}, layout {index}")
  return left_out


def test_minimap_window_numbers():
  """Hand-computed: 6 m / 0.25 m = 24 rows, 16 m / 0.25 m = 64 columns, walker at column 16."""
  cfg = make_config("full")
  assert cfg.minimap_shape == (24, 64)
  assert cfg.minimap_back_cells == 16


@pytest.mark.parametrize("body", BODIES)
def test_minimap_matches_naive_rasteriser(bodies, body):
  """`state.obs.minimap` of every rollout state equals the naive rasteriser of the state's
  layout around the torso's x, y = qpos[0:2] (slide joints of the Ball, free joint of the
  Ant); cells too close to call in float32 (see EPS), at most 1 %, are left out."""
  roll = bodies.rollout(body)
  states = roll.states
  h, w = roll.env.cfg.minimap_shape
  maps = states.obs.minimap.reshape(-1, h, w)
  left_out = assert_matches_naive(maps, states.data.qpos[..., :2].reshape(-1, 2),
                                  states.info.layout.reshape(-1), roll.env.pool, roll.env.cfg)
  assert left_out <= 0.01 * maps.size


@functools.partial(jax.jit, static_argnums=2)
def _windows(cmap: jax.Array, positions: jax.Array, cfg) -> jax.Array:
  """minimap.minimap of one course map at each of (N, 2) positions: (N, H, W)."""
  return jax.vmap(lambda p: minimap.minimap(cmap, p, cfg))(positions)


def sweep_positions(cfg, seed: int = 0) -> np.ndarray:
  """(N, 2) float32 positions over every other cell from the back wall to the end wall, at a
  random spot of each cell clear of its edges, at three heights across the width."""
  a, cell = cfg.arena, cfg.minimap_cell
  cells = np.arange(0, int(round((a.course_length - a.back_wall_x) / cell)), 2)
  spots = np.random.default_rng(seed).uniform(0.05, 0.95, len(cells))
  xs = a.back_wall_x + (cells + spots) * cell
  ys = a.width / 2.0 - cell * np.array([1.3, 11.6, 22.8])
  return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2).astype(np.float32)


@pytest.mark.parametrize("arena_name", ["short", "full"])
def test_minimap_sweep_over_the_course(arena_name):
  """`minimap.minimap` on `minimap.course_map` at positions swept from the back wall to the end
  wall (beyond any rollout's reach) and across the width, on three layouts, equals the naive
  rasteriser."""
  cfg = make_config(arena_name)
  pool = arena.make_layouts(cfg.arena, "train")
  positions = sweep_positions(cfg)
  for index in (0, 1, 7):
    cmap = minimap.course_map(jax.tree.map(lambda x: x[index], pool), cfg)
    maps = np.asarray(_windows(cmap, positions, cfg))
    left_out = assert_matches_naive(maps, positions, np.full(len(positions), index), pool, cfg)
    assert left_out <= 0.01 * maps.size


@pytest.mark.bodies("ball")
def test_minimap_walls_are_the_physics_walls(bodies):
  """The naive rectangles are the visible wall boxes of the MuJoCo model cut at the corridor's
  sides, with the walls where reset put them (C MuJoCo geom poses after mj_forward)."""
  roll = bodies.rollout("ball")
  env, m = roll.env, roll.env.mj_model
  state, half = roll.at(0), env.cfg.arena.width / 2.0
  for i in range(N_ENVS):
    d = mujoco.MjData(m)
    d.qpos[:] = state.data.qpos[i]
    d.mocap_pos[:] = state.data.mocap_pos[i]
    mujoco.mj_forward(m, d)
    rects = naive_rects(env.pool, int(state.info.layout[i]), env.cfg)
    for j, rect in enumerate(rects):
      g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"wall_{j}")
      centre, size = d.geom_xpos[g], m.geom_size[g]
      box = [centre[0] - size[0], centre[0] + size[0],
             max(centre[1] - size[1], -half), min(centre[1] + size[1], half)]
      np.testing.assert_allclose(box, rect, atol=1e-5)
    np.testing.assert_allclose(
        rects, np.asarray(arena.wall_rects(jax.tree.map(lambda x: x[int(state.info.layout[i])],
                                                        env.pool), env.cfg.arena)), atol=1e-6)
