"""experiments.subgoal_use: blocks and their summary from hand-made traces."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import subgoal_use
from experiments.paths import Step


def _trace(pos, subgoal, new_block, alive, success=None):
  """A (T, 1) trace of one env from per-step lists."""
  col = lambda x, dt: np.asarray(x, dt)[:, None]
  pos = np.asarray(pos, np.float32)[:, None, :]
  success = [False] * len(subgoal) if success is None else success
  return Step(pos=pos, subgoal=col(subgoal, np.int32), new_block=col(new_block, bool),
              alive=col(alive, bool), reward=col([0.0] * len(subgoal), np.float32),
              success=col(success, bool))


def test_blocks_measure_along_the_subgoal_and_end_before_the_reset():
  # Two blocks of 2 steps: +x (moves 1 m in x), then +y (0.05 m: stalled); the episode ends on
  # step 3 and step 4 holds the next episode's start at the origin, which must not count.
  trace = _trace(pos=[[0, 0], [0.5, 0], [1, 0], [1, 0.05], [0, 0]],
                 subgoal=[0, 0, 2, 2, 0], new_block=[1, 0, 1, 0, 1], alive=[1, 1, 1, 1, 0],
                 success=[0, 0, 0, 1, 0])
  rows = subgoal_use.blocks(trace, stall_m=0.1)
  assert [r["subgoal"] for r in rows] == [0, 2]
  assert rows[0]["along"] == pytest.approx(1.0) and rows[0]["dx"] == pytest.approx(1.0)
  assert not rows[0]["stalled"]
  assert rows[1]["along"] == pytest.approx(0.05) and rows[1]["stalled"]  # pos[3] - pos[2]
  s = subgoal_use.summarize("run", trace, rows)
  assert s["success"] == 1.0 and s["blocks"] == 2
  assert s["subgoal_share"] == [0.5, 0, 0.5, 0, 0, 0, 0, 0]
  assert s["stalled_subgoal_share"] == [0, 0, 1.0, 0, 0, 0, 0, 0]
  assert s["median_x_reached"] == pytest.approx(1.0)


def test_diagonal_subgoal_pays_the_projection():
  trace = _trace(pos=[[0, 0], [1, 1], [1, 1]], subgoal=[1, 1, 1], new_block=[1, 0, 1],
                 alive=[1, 1, 1])
  rows = subgoal_use.blocks(trace)
  assert rows[0]["along"] == pytest.approx(np.sqrt(2.0), rel=1e-6)
  assert rows[1]["stalled"]  # the last block: from pos[2] to pos[2]
