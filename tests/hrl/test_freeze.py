"""Freezing a level keeps its parameters, optimiser state and normaliser bitwise unchanged over
jitted updates, while the other level trains."""

import jax
import numpy as np
import pytest

UPDATES = 2


def _run(compiled, state):
  metrics = []
  for _ in range(UPDATES):
    state, m = compiled.update(state)
    metrics.append(m)
  return jax.device_get((state, metrics))


@pytest.fixture(scope="module")
def after_hl_frozen(hl_frozen, state0):
  return _run(hl_frozen, state0)


@pytest.fixture(scope="module")
def after_ll_frozen(ll_frozen, state0):
  return _run(ll_frozen, state0)


def _bitwise_equal(a, b) -> bool:
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  assert jax.tree.structure(a) == jax.tree.structure(b)
  return all(np.asarray(x).dtype == np.asarray(y).dtype and np.shape(x) == np.shape(y)
             and np.asarray(x).tobytes() == np.asarray(y).tobytes() for x, y in zip(la, lb))


def _every_leaf_changed(a, b) -> bool:
  return all(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _adam_count(opt_state) -> int:
  counts = [int(x) for x in jax.tree.leaves(opt_state) if np.asarray(x).dtype.kind in "iu"]
  assert len(set(counts)) == 1, counts
  return counts[0]


def _samples_seen(normalizer) -> int:
  """The normaliser's sample count (brax keeps it as a 64-bit hi/lo pair)."""
  c = normalizer.count
  return int(c.hi) * 2**32 + int(c.lo) if hasattr(c, "lo") else int(c)


def _real_ll_steps(cfg, start_steps) -> int:
  """LL steps of UPDATES rollouts that belong to a running episode, from each env's step count
  at the start: an episode truncated mid-block is held to the block's end, then restarts.
  (Nothing terminates this early: the ball cannot fall and is far from the goal.)"""
  total = 0
  for step in map(int, start_steps):
    for _ in range(UPDATES * cfg.blocks_per_rollout):
      for _ in range(cfg.k):
        step += 1
        total += 1
        if step >= cfg.env.time_limit:
          break
      step = 0 if step >= cfg.env.time_limit else step
  return total


def _assert_unchanged(level, level0):
  assert _bitwise_equal(level.params.nets, level0.params.nets)
  assert _bitwise_equal(level.params.normalizer, level0.params.normalizer)
  assert _bitwise_equal(level.opt_state, level0.opt_state)


def _assert_trained(level, level0, ppo, samples):
  assert _every_leaf_changed(level.params.nets, level0.params.nets)
  # The normaliser saw the `samples` real samples of the updates only; Adam took every
  # minibatch step.
  assert _samples_seen(level.params.normalizer) == _samples_seen(level0.params.normalizer) + samples
  assert not _bitwise_equal(level.params.normalizer.mean, level0.params.normalizer.mean)
  assert _adam_count(level.opt_state) == (_adam_count(level0.opt_state)
                                          + UPDATES * ppo.update_epochs * ppo.num_minibatches)


def _assert_zero_terms(terms):
  assert all(float(x) == 0.0 for x in jax.tree.leaves(terms))


def test_freeze_hl(hl_frozen, state0, after_hl_frozen):
  cfg = hl_frozen.trainer.cfg
  state, metrics = after_hl_frozen
  state0 = jax.device_get(state0)
  _assert_unchanged(state.hl, state0.hl)
  _assert_trained(state.ll, state0.ll, cfg.ll, _real_ll_steps(cfg, state0.carry.env.info.step))
  assert int(state.update) == UPDATES
  for m in metrics:
    _assert_zero_terms(m.hl)
    assert float(m.ll.entropy) != 0.0 and float(m.ll.value) > 0.0


def test_freeze_ll(ll_frozen, state0, after_ll_frozen):
  cfg = ll_frozen.trainer.cfg
  state, metrics = after_ll_frozen
  state0 = jax.device_get(state0)
  _assert_unchanged(state.ll, state0.ll)
  _assert_trained(state.hl, state0.hl, cfg.hl, UPDATES * cfg.num_envs * cfg.blocks_per_rollout)
  assert int(state.update) == UPDATES
  for m in metrics:
    _assert_zero_terms(m.ll)
    assert float(m.hl.entropy) > 0.0 and float(m.hl.value) > 0.0


def test_frozen_runs_share_the_rollout(after_hl_frozen, after_ll_frozen):
  """The first rollout of both runs acts with the same initial parameters, so its metrics agree:
  freezing changes what is trained, not how the agent acts before it trains."""
  m_hl, m_ll = after_hl_frozen[1][0], after_ll_frozen[1][0]
  for name in ("task_reward", "guide_reward", "hl_reward", "episodes", "return_sum"):
    np.testing.assert_allclose(getattr(m_hl, name), getattr(m_ll, name), rtol=1e-5, atol=1e-7)


def test_hl_warmup_holds_the_hl_then_trains_it(hl_warmup, state0):
  """With a one-update HL warm-up, the first update leaves the HL bitwise as it was (its loss
  terms zero) while the LL trains; the second update trains the HL."""
  assert hl_warmup.trainer.cfg.hl_warmup_updates == 1
  update = hl_warmup.update
  first, m1 = jax.device_get(update(state0))
  second, m2 = jax.device_get(update(first))
  start = jax.device_get(state0)
  _assert_unchanged(first.hl, start.hl)
  _assert_zero_terms(m1.hl)
  assert _every_leaf_changed(first.ll.params.nets, start.ll.params.nets)
  assert _every_leaf_changed(second.hl.params.nets, first.hl.params.nets)
  assert float(m2.hl.entropy) > 0.0
