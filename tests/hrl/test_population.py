"""Populations: member i of a population run follows the single-seed run of seed i, members
differ, and checkpoints of single-seed runs from before populations still load."""

import jax
import numpy as np
import pytest

from hrljax.hrl import population
from hrljax.run import checkpoint, loop

from tests.run.conftest import tiny_config

UPDATES = 3
SEEDS = (0, 3)


def _train(cfg, updates: int = UPDATES):
  fns = loop.compiled(cfg)
  state = fns.init(loop.member_keys(cfg.member_seeds))
  for _ in range(updates):
    state, _ = fns.update(state)
  return jax.device_get(state)


@pytest.fixture(scope="module")
def pop():
  """Two members (seeds 0 and 3) after three updates."""
  return _train(tiny_config(seeds=SEEDS))


def _abs_diffs(a, b) -> np.ndarray:
  """Every leaf entry's |a - b|, flattened into one array."""
  return np.concatenate([np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64)).ravel()
                         for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))])


def _max_abs_diff(a, b) -> float:
  return float(np.max(_abs_diffs(a, b)))


@pytest.mark.parametrize("i", [0, 1])
def test_member_equals_the_single_seed_run(pop, i):
  """Member i after three updates against the population of one with seed i: the key and the
  update counter bitwise; the networks of both levels not bitwise but close.

  XLA's batched matmuls (vmap adds a batch dimension) sum in another order than the unbatched
  ones, so gradients differ by ~1e-9 relative. Adam's first step divides the gradient by its own
  magnitude, so where a gradient is near zero that difference becomes up to a learning rate
  (3e-4) a step. Measured on this CPU (seeds 0 and 3, tiny config, two sessions): 3 and 9 of
  656,494 parameters differ by more than 1e-5 (at most 1.7e-5 and 4.2e-4), 32 by more than
  1e-6, median 1e-8 to 2e-9; in the first, the gap came from the first update and did not grow
  over four. The bound asserted: no parameter off by more than 3 learning rates, fewer than 1 in
  10,000 by more than 1e-5, median below 1e-7."""
  single = _train(tiny_config(seed=SEEDS[i]))
  assert int(pop.update) == int(single.update) == UPDATES
  np.testing.assert_array_equal(pop.rng[i], single.rng[0])
  nets = lambda s: [population.member(s.hl.params.nets, i if s is pop else 0),
                    population.member(s.ll.params.nets, i if s is pop else 0)]
  d = _abs_diffs(nets(pop), nets(single))
  assert d.max() < 3 * 3e-4 and np.mean(d > 1e-5) < 1e-4 and np.median(d) < 1e-7, (
      d.max(), int(np.sum(d > 1e-5)), np.median(d))
  norm = lambda s, j: population.member(s.ll.params.normalizer.mean, j)
  for a, b in zip(jax.tree.leaves(norm(pop, i)), jax.tree.leaves(norm(single, 0))):
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_members_differ(pop):
  a, b = (population.member(pop.ll.params.nets, i) for i in range(2))
  assert _max_abs_diff(a, b) > 1e-3
  assert not np.array_equal(pop.rng[0], pop.rng[1])


def test_repeated_seeds_are_refused():
  with pytest.raises(ValueError, match="seeds repeat"):
    tiny_config(seeds=(1, 1)).validate()


def test_a_single_seed_checkpoint_from_before_populations_loads(pop, tmp_path):
  """A checkpoint without the member axis (as single-seed runs wrote them) restores as the
  population of one; asked as a population of two, it is refused."""
  legacy = checkpoint.Checkpoint(hl=population.member(pop.hl, 1),
                                 ll=population.member(pop.ll, 1), rng=pop.rng[1],
                                 update=pop.update)
  checkpoint.save(str(tmp_path), legacy)
  trainer = loop.compiled(tiny_config()).trainer
  restored = checkpoint.restore(str(tmp_path), checkpoint.like(trainer.init_levels, 1))
  assert restored.rng.shape == (1, 2) and int(restored.update) == UPDATES
  assert _max_abs_diff(population.member(restored.ll, 0), population.member(pop.ll, 1)) == 0
  with pytest.raises(ValueError, match="single-seed run"):
    checkpoint.restore(str(tmp_path), checkpoint.like(trainer.init_levels, 2))


def test_a_population_checkpoint_refuses_another_size(pop, tmp_path):
  checkpoint.save(str(tmp_path), checkpoint.Checkpoint(hl=pop.hl, ll=pop.ll, rng=pop.rng,
                                                       update=pop.update))
  trainer = loop.compiled(tiny_config()).trainer
  restored = checkpoint.restore(str(tmp_path), checkpoint.like(trainer.init_levels, 2))
  assert _max_abs_diff(restored.hl, pop.hl) == 0
  with pytest.raises(ValueError, match="population of 2, not 3"):
    checkpoint.restore(str(tmp_path), checkpoint.like(trainer.init_levels, 3))
