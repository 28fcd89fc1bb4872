"""Invariants of the hierarchical rollout on the tiny config (see conftest): step counts, held
steps after a mid-block episode end, restarts at block boundaries, and the guiding reward
recomputed from the recorded positions."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.hrl import targets

STEPS_LEFT = 30
"""The rollouts start this many steps before the episodes' time limit: with k = 20 every episode
is truncated at step 9 of the second block, which leaves ten held steps."""


@pytest.fixture(scope="module")
def rollouts(hl_frozen, state0, rollout):
  """Two consecutive rollouts of one update each, from fresh episodes that are STEPS_LEFT steps
  from their time limit."""
  env = state0.carry.env
  late = jnp.full_like(env.info.step, hl_frozen.trainer.cfg.env.time_limit - STEPS_LEFT)
  counted = jnp.zeros_like(env.info.episode_return)  # not a staggered (uncounted) episode
  carry = state0.carry.replace(env=env.replace(info=env.info.replace(step=late,
                                                                    episode_return=counted)))
  between, first = rollout(state0, carry)
  after, second = rollout(state0, between)
  return jax.device_get((first, between, second, after))


def _pos(body):
  """Global (x, y) from the LL inputs' `body`, which ends with x, y, cos and sin of heading."""
  return body[..., -4:-2]


def test_step_counts(hl_frozen, rollouts):
  cfg, first = hl_frozen.trainer.cfg, rollouts[0]
  assert first.ll.valid.shape == (cfg.blocks_per_rollout, cfg.k, cfg.num_envs)
  assert first.ll.valid.size == cfg.num_envs * cfg.k * cfg.blocks_per_rollout
  assert hl_frozen.trainer.steps_per_update == cfg.steps_per_update == first.ll.valid.size
  assert first.decision.subgoal.shape == (cfg.blocks_per_rollout, cfg.num_envs)
  assert first.ll_value_end.shape == first.hl_value_end.shape == (cfg.blocks_per_rollout,
                                                                  cfg.num_envs)


def test_mid_block_truncation_holds_the_rest_of_the_block(hl_frozen, rollouts):
  k = hl_frozen.trainer.cfg.k
  end = STEPS_LEFT - k - 1  # index of the truncating step in the second block
  blocks = rollouts[0]
  s = blocks.ll
  expected_trunc = np.zeros(s.valid.shape, bool)
  expected_trunc[1, end] = True
  np.testing.assert_array_equal(s.truncated, expected_trunc)
  assert not s.terminated.any()
  expected_valid = np.ones(s.valid.shape, bool)
  expected_valid[1, end + 1:] = False
  np.testing.assert_array_equal(s.valid, expected_valid)
  held = ~s.valid
  # Held steps carry no reward, and their state stays frozen at the episode's final
  # observation, so their value is the bootstrap b^L of that observation.
  assert np.all(s.task_reward[held] == 0.0) and np.all(s.guide_reward[held] == 0.0)
  assert np.count_nonzero(s.task_reward[~held]) > 0.9 * np.count_nonzero(~held)
  for leaf in jax.tree.leaves(s.inp):
    final = np.broadcast_to(leaf[1, end + 1], leaf[1, end + 1:].shape)
    np.testing.assert_array_equal(leaf[1, end + 1:], final)
  final_value = np.broadcast_to(blocks.ll_value_end[1], s.value[1, end + 1:].shape)
  np.testing.assert_allclose(s.value[1, end + 1:], final_value, rtol=1e-5, atol=1e-5)
  # The episode's return (it began with this rollout) sums its task rewards; the HL's reward
  # sums each block's.
  np.testing.assert_allclose(s.episode_return[1, end], s.task_reward.sum(axis=(0, 1)),
                             rtol=1e-4, atol=1e-4)
  hl_r, hl_term, hl_trunc = targets.hl_rewards(blocks)
  np.testing.assert_allclose(hl_r, s.task_reward.sum(axis=1), rtol=1e-5)
  np.testing.assert_array_equal(hl_trunc, np.arange(2)[:, None] == np.ones(s.valid.shape[2]))
  assert not np.any(hl_term)


def test_episodes_restart_at_block_boundaries(hl_frozen, rollouts):
  """The truncated episodes restart at the next block boundary, near the origin, with a fresh
  step count; every HL decision is taken at the observation its block starts from."""
  cfg = hl_frozen.trainer.cfg
  first, between, second, after = rollouts
  assert not np.any(between.env.done) and np.all(between.env.info.step == 0)
  start = second.decision.start_pos[0]
  assert np.all(np.abs(start) <= cfg.env.init_pos_noise + 1e-6)
  assert np.all(np.linalg.norm(_pos(first.ll.inp.body[1, -1]) - start, axis=-1) > 0.0)
  assert np.all(second.ll.valid) and not np.any(second.ll.truncated | second.ll.terminated)
  assert np.all(after.env.info.step == cfg.unroll_length)
  for blocks in (first, second):
    np.testing.assert_allclose(blocks.decision.start_pos, _pos(blocks.ll.inp.body[:, 0]),
                               atol=1e-6)
    assert np.all((blocks.decision.subgoal >= 0) & (blocks.decision.subgoal < 8))
    assert np.all(blocks.decision.logp <= 0.0)


def test_guiding_reward_recomputed_from_positions(hl_frozen, rollouts):
  """r^L of a valid step = (pos after the step - block start) . g / k for its block (projection),
  computed here in numpy from the rollout's positions and subgoals."""
  cfg = hl_frozen.trainer.cfg
  s, d = rollouts[0].ll, rollouts[0].decision
  # The position after each step is the next step's input position, and after a block's last
  # step the next block's start (block 1's last step is held: left out).
  np.testing.assert_allclose(s.pos[:, :-1], _pos(s.inp.body[:, 1:]), atol=1e-6)
  np.testing.assert_allclose(s.pos[0, -1], d.start_pos[1], atol=1e-6)
  # An independent reference for the projection metric: the displacement since the block's
  # start, projected on the unit vector at subgoal * 45 degrees, over k.
  assert cfg.guide_metric == "projection"
  angle = np.radians(45.0 * np.asarray(d.subgoal))  # (n_blocks, B)
  unit = np.stack([np.cos(angle), np.sin(angle)], axis=-1)[:, None]  # (n_blocks, 1, B, 2)
  delta = np.asarray(s.pos, np.float64) - np.asarray(d.start_pos, np.float64)[:, None]
  expected = np.sum(delta * unit, axis=-1) / cfg.k
  np.testing.assert_allclose(np.where(s.valid, s.guide_reward, 0.0),
                             np.where(s.valid, expected, 0.0), rtol=1e-4, atol=1e-6)
  assert np.count_nonzero(s.guide_reward[s.valid]) > 0.9 * np.count_nonzero(s.valid)


def test_staggered_first_episodes_are_left_out_of_episode_statistics(state0):
  """Training starts each env's first episode at a random step count (so the batch's episodes
  do not end together); those shortened episodes carry a NaN return and are not counted."""
  info = jax.device_get(state0.carry.env.info)
  assert len(np.unique(info.step)) > len(info.step) // 2
  assert np.all(np.isnan(info.episode_return))


def test_progress_form_pays_each_step_its_own_movement(hl_frozen, state0):
  """With guide_form 'progress' the rollout pays each valid step its displacement along the
  subgoal (projection): the block's first step from the decision's start, each later step from
  the position the step before it ended at; numpy from the recorded positions."""
  trainer = hl_frozen.trainer
  progress = dataclasses.replace(trainer.rollout, guide_form="progress")
  run = jax.jit(lambda s, c: progress.run(s.hl.params, s.ll.params, c,
                                          trainer.cfg.blocks_per_rollout))
  _, blocks = jax.device_get(run(state0, state0.carry))
  s, d = blocks.ll, blocks.decision
  before = np.concatenate([np.asarray(d.start_pos)[:, None], np.asarray(s.pos)[:, :-1]], axis=1)
  angle = np.radians(45.0 * np.asarray(d.subgoal))
  unit = np.stack([np.cos(angle), np.sin(angle)], axis=-1)[:, None]
  expected = np.sum((np.asarray(s.pos, np.float64) - before) * unit, axis=-1)
  np.testing.assert_allclose(np.where(s.valid, s.guide_reward, 0.0),
                             np.where(s.valid, expected, 0.0), rtol=1e-4, atol=1e-6)
  whole = np.all(s.valid, axis=1)  # (n_blocks, B): blocks without a held step
  along = np.sum((np.asarray(s.pos)[:, -1] - np.asarray(d.start_pos)) * unit[:, 0], axis=-1)
  np.testing.assert_allclose(np.sum(s.guide_reward, axis=1)[whole], along[whole], rtol=1e-4,
                             atol=1e-5)
  assert np.count_nonzero(whole) > 0
