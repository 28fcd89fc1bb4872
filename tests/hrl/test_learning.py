"""A tiny end-to-end learning test: with the HL frozen (so its subgoals stay those of a random
policy), a few dozen jitted updates teach the Ball's LL to follow them.

On the tiny config (see conftest) the mean guiding reward per real LL step starts at about 0 (a
random LL moves no more along its subgoal than against it). Measured on this machine over init
seeds 0-9, the mean of the first five of 60 updates lay in [-0.0008, 0.0020] and that of the
last ten in [0.0042, 0.0064] (0.0047 for seed 0, the one tested). With 50 updates the slowest
seed of an earlier sweep was still at 0.0012, so 60 it is. The thresholds leave the worst seed
a margin of 1.7x (last) and 2x (gain).
"""

import jax
import numpy as np

UPDATES = 60
FIRST, LAST = 5, 10
MIN_LAST = 0.0025
"""The last updates' mean guiding reward must exceed this..."""
MIN_GAIN = 0.002
"""...and the first updates' mean by this much."""


def test_ll_learns_to_follow_subgoals(hl_frozen, state0):
  state = state0
  guide = []
  for _ in range(UPDATES):
    state, metrics = hl_frozen.update(state)
    guide.append(metrics.guide_reward)
  guide = np.asarray(jax.device_get(guide))
  assert np.all(np.isfinite(guide))
  first, last = guide[:FIRST].mean(), guide[-LAST:].mean()
  assert last > MIN_LAST and last - first > MIN_GAIN, (first, last, guide.round(4))
