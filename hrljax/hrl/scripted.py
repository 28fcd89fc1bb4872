"""A hand-written HL from the HL's own input: the subgoal towards the gap of the next wall.

The `hrl-scripted` agent replaces the learned HL with this rule, so that an LL can be trained
under an HL that is known to carry the navigation: what a transferred HL could give a new body
at best, and whether that LL learns to follow it. The rule reads only what the learned HL
sees (`networks.HLInput`: the minimap and the global pose), so it runs wherever the HL runs
(training, evaluation, `hrljax.load_policy`, rendering):

1. the walker's own mark is cleared from the minimap (it would read as a wall);
2. the next wall is the first column, from the walker's column back by the mark's radius
   onwards, with a set cell that is not an end wall (a column set from edge to edge);
3. its gap is the rows beyond the wall's tip, on the side the wall does not jut from;
4. the aim is the middle of the gap, `AIM_BEFORE_M` before the wall while the walker is not
   yet in the gap's band (at least `GAP_MARGIN_M` beyond the tip), `AIM_PAST_M` past it once
   it is;
5. the subgoal is the one of the 8 directions nearest to the way to the aim; with no wall
   ahead, east.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from hrljax.envs import minimap
from hrljax.envs.config import EnvConfig
from hrljax.hrl.config import N_SUBGOALS

AIM_BEFORE_M = 0.5
"""How far before the next wall the aim lies while the walker is outside the gap's band,
metres: it lines up with the gap first instead of cutting into the wall's tip."""
AIM_PAST_M = 1.0
"""How far past the next wall the aim lies once the walker is in the gap's band, metres: the
way then points mostly down the corridor, through the gap."""
GAP_MARGIN_M = 0.6
"""How far beyond the wall's tip the walker must be to count as in the gap's band, metres: a
body up to 0.55 m across its middle clears the tip when the aim turns down the corridor (the
ball is 0.3 m); the narrowest gap (1.5 m) still has a band 0.9 m wide."""


def aim_point(window: jax.Array, pos: jax.Array, cfg: EnvConfig) -> tuple[jax.Array, jax.Array]:
  """Where the rule steers a walker at `pos` (2,) that sees minimap `window` (H, W).

  Returns:
    ((2,) the aim point relative to the walker, metres, world frame; () bool, a wall is
    ahead within the window).
  """
  h, w = cfg.minimap_shape
  cell, r = cfg.minimap_cell, cfg.minimap_mark_radius
  row_w, col_w = minimap.walker_cell(pos, cfg)
  rows, cols = jnp.arange(h), jnp.arange(w)
  mark = (jnp.abs(rows - row_w) <= r)[:, None] & (jnp.abs(cols - col_w) <= r)[None, :]
  seen = window > 0.5
  walls = seen & ~mark
  wall_col = jnp.any(walls, axis=0) & ~jnp.all(seen, axis=0) & (cols >= col_w - r)
  c = jnp.argmax(wall_col)
  column = walls[:, c]
  from_left = jnp.sum(column[: h // 2]) >= jnp.sum(column[h // 2:])
  tip_left = jnp.max(jnp.where(column, rows, -1))   # last wall row of a wall from the left
  tip_right = jnp.min(jnp.where(column, rows, h))   # first wall row of a wall from the right
  top = cfg.arena.width / 2.0
  gap_row = jnp.where(from_left, (tip_left + h) / 2.0, (tip_right - 1) / 2.0)
  gap_y = top - (gap_row + 0.5) * cell
  in_gap = jnp.where(from_left, pos[1] < top - (tip_left + 1) * cell - GAP_MARGIN_M,
                     pos[1] > top - tip_right * cell + GAP_MARGIN_M)
  walker_col = (pos[0] - minimap.map_origin(cfg)) / cell - minimap.window_start(pos[0], cfg)
  dx = (c + 0.5 - walker_col) * cell + jnp.where(in_gap, AIM_PAST_M, -AIM_BEFORE_M)
  return jnp.stack([dx, gap_y - pos[1]]), jnp.any(wall_col)


def subgoal(window: jax.Array, pos: jax.Array, cfg: EnvConfig) -> jax.Array:
  """() int32 the scripted subgoal of a walker at `pos` (2,) seeing `window` (H, W): the
  direction nearest to `aim_point`'s, or 0 (east) with no wall ahead."""
  aim, ahead = aim_point(window, pos, cfg)
  step = 2.0 * jnp.pi / N_SUBGOALS
  nearest = jnp.round(jnp.arctan2(aim[1], aim[0]) / step).astype(jnp.int32) % N_SUBGOALS
  return jnp.where(ahead, nearest, 0).astype(jnp.int32)
