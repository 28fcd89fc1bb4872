"""Both levels' advantages and value targets on a hand-built rollout, against numpy loops and
hand-written returns.

The rollout has n = 3 blocks of k = 4 steps in B = 5 envs (step t = j * k + i of block j):
  env 0: no episode end;
  env 1: terminates at (0, 1), steps (0, 2), (0, 3) held; a new episode truncates at (2, 3),
         the rollout's last step;
  env 2: truncates mid-block at (1, 2), step (1, 3) held; a new episode from block 2;
  env 3: terminates at (1, 3), the last step of its block; a new episode from block 2;
  env 4: truncates at (0, 3), the last step of its block; a new episode terminates at (2, 0).
As in the rollout, held steps carry zero rewards, are not valid, and their value is b^L of the
episode's final observation, which is also the block's `ll_value_end`.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.hrl import targets
from hrljax.hrl.config import PPOConfig
from hrljax.hrl.acting import Decision
from hrljax.hrl.rollout import Block, LLStep

N, K, B = 3, 4, 5
TERMINATED = [(0, 1, 1), (1, 3, 3), (2, 0, 4)]  # (block, step, env)
TRUNCATED = [(2, 3, 1), (1, 2, 2), (0, 3, 4)]


@dataclasses.dataclass
class Raw:
  """The rollout as numpy arrays: LL fields [N, K, B], HL fields [N, B], bootstraps [B]."""

  task: np.ndarray
  guide: np.ndarray
  value: np.ndarray
  term: np.ndarray
  trunc: np.ndarray
  valid: np.ndarray
  ll_end: np.ndarray
  hl_value: np.ndarray
  hl_end: np.ndarray
  ll_boot: np.ndarray
  hl_boot: np.ndarray


def make_raw(seed: int = 0) -> Raw:
  rng = np.random.default_rng(seed)
  term = np.zeros((N, K, B), bool)
  trunc = np.zeros((N, K, B), bool)
  for j, i, b in TERMINATED:
    term[j, i, b] = True
  for j, i, b in TRUNCATED:
    trunc[j, i, b] = True
  ends = term | trunc
  # A step is held when an earlier step of its block ended the episode.
  valid = ~(np.cumsum(ends, axis=1) - ends).astype(bool)
  task = np.where(valid, rng.normal(size=(N, K, B)), 0.0)
  guide = np.where(valid, rng.normal(size=(N, K, B)), 0.0)
  ll_end = rng.normal(size=(N, B))
  value = np.where(valid, rng.normal(size=(N, K, B)), ll_end[:, None, :])
  f = lambda x: np.asarray(x, np.float32)
  return Raw(task=f(task), guide=f(guide), value=f(value), term=term, trunc=trunc, valid=valid,
             ll_end=f(ll_end), hl_value=f(rng.normal(size=(N, B))),
             hl_end=f(rng.normal(size=(N, B))), ll_boot=f(rng.normal(size=B)),
             hl_boot=f(rng.normal(size=B)))


def to_block(raw: Raw, success: np.ndarray | None = None) -> Block:
  """The `Block` the rollout would have returned (inputs and actions are placeholders); the
  terminations `success` [N, K, B] marks reached the goal (default: none did)."""
  z = jnp.zeros((N, K, B))
  ll = LLStep(inp=jnp.zeros((N, K, B, 1)), raw_action=jnp.zeros((N, K, B, 2)), logp=z,
              value=jnp.asarray(raw.value), task_reward=jnp.asarray(raw.task),
              guide_reward=jnp.asarray(raw.guide), terminated=jnp.asarray(raw.term),
              truncated=jnp.asarray(raw.trunc),
              success=jnp.zeros((N, K, B), bool) if success is None else jnp.asarray(success),
              unstable=jnp.zeros((N, K, B), bool), valid=jnp.asarray(raw.valid),
              pos=jnp.zeros((N, K, B, 2)), episode_return=z)
  decision = Decision(subgoal=jnp.zeros((N, B), jnp.int32), logp=jnp.zeros((N, B)),
                      value=jnp.asarray(raw.hl_value), hl_in=jnp.zeros((N, B, 1)),
                      start_pos=jnp.zeros((N, B, 2)))
  return Block(ll=ll, decision=decision, ll_value_end=jnp.asarray(raw.ll_end),
               hl_value_end=jnp.asarray(raw.hl_end))


def hl_reference(raw: Raw, gamma: float, lam: float, scale: float = 1.0):
  """HL advantages [N, B] by a loop over blocks: one transition per block, gamma once per block,
  the transition ends where its episode ends, bootstrapping on truncation only."""
  adv = np.zeros((N, B))
  for b in range(B):
    acc = 0.0
    for j in reversed(range(N)):
      reward = scale * sum(raw.task[j, i, b] for i in range(K) if raw.valid[j, i, b])
      if raw.term[j, :, b].any():
        v_next, cont = 0.0, 0.0
      elif raw.trunc[j, :, b].any():
        v_next, cont = raw.hl_end[j, b], 0.0
      else:
        v_next, cont = (raw.hl_value[j + 1, b] if j + 1 < N else raw.hl_boot[b]), 1.0
      acc = reward + gamma * v_next - raw.hl_value[j, b] + gamma * lam * cont * acc
      adv[j, b] = acc
  return adv, adv + raw.hl_value


def ll_reference(raw: Raw, gamma: float, lam: float, reward: str, mode: str, scale: float = 1.0,
                 boundary: float = 0.0, fall: float = 0.0):
  """LL advantages [N * K, B] by a loop over steps; NaN on held steps (never trained on). Every
  termination of the hand-built rollout is a fall (none reaches the goal)."""
  r = scale * ((raw.guide if reward == "guide" else raw.task) + fall * raw.term)
  adv = np.full((N * K, B), np.nan)
  for b in range(B):
    acc = 0.0
    for t in reversed(range(N * K)):
      j, i = divmod(t, K)
      if not raw.valid[j, i, b]:
        continue
      g = gamma * boundary if mode == "block" and i == K - 1 else gamma
      if mode == "block" and i == K - 1 and not boundary:
        v_next, cont = 0.0, 0.0  # every subgoal an independent task: nothing after its block
      elif raw.term[j, i, b]:
        v_next, cont = 0.0, 0.0
      elif raw.trunc[j, i, b]:
        v_next, cont = raw.ll_end[j, b], 0.0
      elif i + 1 < K:
        v_next, cont = raw.value[j, i + 1, b], 1.0
      else:
        v_next, cont = (raw.value[j + 1, 0, b] if j + 1 < N else raw.ll_boot[b]), 1.0
      acc = r[j, i, b] + g * v_next - raw.value[j, i, b] + g * lam * cont * acc
      adv[t, b] = acc
  return adv, adv + raw.value.reshape(N * K, B)


def test_hl_rewards_sum_each_block():
  raw = make_raw()
  r, term, trunc = targets.hl_rewards(to_block(raw))
  assert r.shape == term.shape == trunc.shape == (N, B)
  np.testing.assert_allclose(r, raw.task.sum(axis=1), rtol=1e-6)
  np.testing.assert_allclose(r[0, 1], raw.task[0, 0, 1] + raw.task[0, 1, 1], rtol=1e-6)
  expected_term = np.zeros((N, B), bool)
  expected_term[[0, 1, 2], [1, 3, 4]] = True
  expected_trunc = np.zeros((N, B), bool)
  expected_trunc[[2, 1, 0], [1, 2, 4]] = True
  np.testing.assert_array_equal(term, expected_term)
  np.testing.assert_array_equal(trunc, expected_trunc)


@pytest.mark.parametrize("lam, scale", [(0.9, 1.0), (0.0, 1.0), (1.0, 0.5)])
def test_hl_targets_match_loop(lam, scale):
  raw = make_raw(1)
  ppo = PPOConfig(discount=0.8, gae_lambda=lam, reward_scale=scale)
  adv, target = targets.hl_targets(to_block(raw), jnp.asarray(raw.hl_boot), ppo)
  ref_adv, ref_target = hl_reference(raw, 0.8, lam, scale)
  np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(target, ref_target, rtol=1e-5, atol=1e-5)


def test_hl_returns_by_hand():
  """With lambda = 1 the HL targets are discounted block returns: gamma^H once per block."""
  raw = make_raw(2)
  g = 0.5
  _, target = targets.hl_targets(to_block(raw), jnp.asarray(raw.hl_boot),
                                 PPOConfig(discount=g, gae_lambda=1.0))
  R = raw.task.sum(axis=1)  # [N, B]; held steps are zero
  expected = {
      (0, 0): R[0, 0] + g * R[1, 0] + g**2 * R[2, 0] + g**3 * raw.hl_boot[0],
      (0, 1): R[0, 1],  # terminated mid-block: the transition ends there, no bootstrap
      (1, 1): R[1, 1] + g * R[2, 1] + g**2 * raw.hl_end[2, 1],  # truncated at rollout end
      (0, 2): R[0, 2] + g * R[1, 2] + g**2 * raw.hl_end[1, 2],  # truncated mid-block
      (2, 2): R[2, 2] + g * raw.hl_boot[2],
      (0, 3): R[0, 3] + g * R[1, 3],
      (0, 4): R[0, 4] + g * raw.hl_end[0, 4],
      (1, 4): R[1, 4] + g * R[2, 4],
  }
  for (j, b), value in expected.items():
    np.testing.assert_allclose(target[j, b], value, rtol=1e-5, err_msg=f"block {j}, env {b}")


def test_hl_never_bootstraps_on_termination():
  raw = make_raw(3)
  ppo = PPOConfig(discount=0.9, gae_lambda=0.95)
  base, _ = targets.hl_targets(to_block(raw), jnp.asarray(raw.hl_boot), ppo)
  # The end values of blocks that terminated, and the bootstrap of env 1 (whose last block was
  # truncated), must not matter.
  raw.hl_end[[0, 1, 2], [1, 3, 4]] += 100.0
  raw.hl_boot[1] += 100.0
  other, _ = targets.hl_targets(to_block(raw), jnp.asarray(raw.hl_boot), ppo)
  np.testing.assert_allclose(base, other, rtol=1e-6)


@pytest.mark.parametrize("mode", ["constant", "block"])
@pytest.mark.parametrize("reward", ["guide", "task"])
@pytest.mark.parametrize("lam", [0.95, 1.0])
def test_ll_targets_match_loop(mode, reward, lam):
  raw = make_raw(4)
  ppo = PPOConfig(discount=0.9, gae_lambda=lam, reward_scale=2.0)
  adv, target = targets.ll_targets(to_block(raw), jnp.asarray(raw.ll_boot), ppo, reward, mode)
  assert adv.shape == target.shape == (N * K, B)
  ref_adv, ref_target = ll_reference(raw, 0.9, lam, reward, mode, 2.0)
  valid = raw.valid.reshape(N * K, B)
  np.testing.assert_allclose(np.asarray(adv)[valid], ref_adv[valid], rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(np.asarray(target)[valid], ref_target[valid], rtol=1e-5, atol=1e-5)


def test_ll_returns_by_hand():
  raw = make_raw(5)
  g = 0.9
  ppo = PPOConfig(discount=g, gae_lambda=1.0)
  block = to_block(raw)
  boot = jnp.asarray(raw.ll_boot)
  r = raw.guide.reshape(N * K, B)
  disc = g ** np.arange(N * K)
  _, const = targets.ll_targets(block, boot, ppo, "guide", "constant")
  # env 0 runs through: the whole rollout's return plus the bootstrap after it.
  np.testing.assert_allclose(const[0, 0], disc @ r[:, 0] + g**12 * raw.ll_boot[0], rtol=1e-5)
  # env 4 truncates at the end of block 0: bootstrap from the block's final observation.
  np.testing.assert_allclose(const[0, 4], disc[:4] @ r[:4, 4] + g**4 * raw.ll_end[0, 4],
                             rtol=1e-5)
  # env 2 truncates mid-block at step 6: bootstrap there, not across the held step.
  np.testing.assert_allclose(const[0, 2], disc[:7] @ r[:7, 2] + g**7 * raw.ll_end[1, 2],
                             rtol=1e-5)
  # env 1 terminates at step 1: no bootstrap.
  np.testing.assert_allclose(const[0, 1], r[0, 1] + g * r[1, 1], rtol=1e-5)
  # Block mode: each block's return stops at its end, gamma = 0 across the boundary.
  _, blk = targets.ll_targets(block, boot, ppo, "guide", "block")
  for b in (0, 3):
    for j in range(N):
      for i in range(K):
        if raw.valid[j, i, b]:
          expected = sum(g ** (m - i) * raw.guide[j, m, b] for m in range(i, K)
                         if raw.valid[j, m, b])
          np.testing.assert_allclose(blk[j * K + i, b], expected, rtol=1e-5, atol=1e-6)


def test_ll_bootstraps_only_at_rollout_end_and_on_truncation():
  raw = make_raw(6)
  ppo = PPOConfig(discount=0.9, gae_lambda=0.95)
  valid = raw.valid.reshape(N * K, B)

  def run(r, mode="constant"):
    adv, _ = targets.ll_targets(to_block(r), jnp.asarray(r.ll_boot), ppo, "guide", mode)
    return np.asarray(adv)[valid]

  base, base_block = run(raw), run(raw, "block")
  changed = dataclasses.replace(raw, ll_end=raw.ll_end.copy(), value=raw.value.copy(),
                                ll_boot=raw.ll_boot.copy())
  # Env 1 terminates at (0, 1): its held values and block-0 end value never count; its final
  # block is truncated, so the rollout's bootstrap does not count for it either. Env 3
  # terminates at the end of block 1.
  changed.ll_end[0, 1] += 100.0
  changed.value[0, 2:, 1] += 100.0
  changed.ll_boot[1] += 100.0
  changed.ll_end[1, 3] += 100.0
  np.testing.assert_allclose(run(changed), base, rtol=1e-6)
  # In block mode no bootstrap crosses a block's end: neither the rollout's bootstrap nor the
  # final observation of a truncation at a block's last step.
  changed.ll_boot[:] += 100.0
  changed.ll_end[0, 4] += 100.0
  np.testing.assert_allclose(run(changed, "block"), base_block, rtol=1e-6)
  # But in constant mode the rollout's bootstrap counts for env 0.
  moved = dataclasses.replace(raw, ll_boot=raw.ll_boot + np.float32(1.0))
  assert not np.allclose(run(moved)[:1], base[:1])


def test_ll_rewards_pick_the_stream():
  raw = make_raw(7)
  block = to_block(raw)
  np.testing.assert_array_equal(targets.ll_rewards(block, "guide"), raw.guide)
  np.testing.assert_array_equal(targets.ll_rewards(block, "task"), raw.task)
  with pytest.raises(ValueError, match="reward must be"):
    targets.ll_rewards(block, "subgoal")


@pytest.mark.parametrize("boundary, fall", [(0.0, -3.0), (0.5, 0.0), (0.5, -3.0), (1.0, 0.0)])
def test_ll_targets_soft_boundary_and_fall_reward_match_loop(boundary, fall):
  """Block mode with gamma^L * `boundary` across subgoal boundaries and `fall` added where an
  episode terminates without success, against the loop."""
  raw = make_raw(4)
  ppo = PPOConfig(discount=0.9, gae_lambda=0.95, reward_scale=2.0)
  adv, target = targets.ll_targets(to_block(raw), jnp.asarray(raw.ll_boot), ppo, "guide",
                                   "block", boundary, fall)
  ref_adv, ref_target = ll_reference(raw, 0.9, 0.95, "guide", "block", 2.0, boundary, fall)
  valid = raw.valid.reshape(N * K, B)
  np.testing.assert_allclose(np.asarray(adv)[valid], ref_adv[valid], rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(np.asarray(target)[valid], ref_target[valid], rtol=1e-5, atol=1e-5)


def test_ll_boundary_discount_one_is_constant_mode():
  raw = make_raw(5)
  ppo = PPOConfig(discount=0.9, gae_lambda=0.95)
  block = to_block(raw)
  soft = targets.ll_targets(block, jnp.asarray(raw.ll_boot), ppo, "guide", "block", 1.0)
  constant = targets.ll_targets(block, jnp.asarray(raw.ll_boot), ppo, "guide", "constant")
  np.testing.assert_allclose(soft[0], constant[0], rtol=1e-6, atol=1e-6)


def test_ll_returns_by_hand_soft_boundary_and_fall():
  """Env 0 never ends: with lambda = 1 its target at block 1's last step is its reward plus
  gamma * 0.5 * (the next block's discounted return); env 1 terminates (falls) at (0, 1): its
  first step's target is r + gamma * (r' - 4), and nothing crosses into block 1."""
  raw = make_raw(6)
  g, beta, fall = 0.5, 0.5, -4.0
  _, target = targets.ll_targets(to_block(raw), jnp.asarray(raw.ll_boot),
                                 PPOConfig(discount=g, gae_lambda=1.0), "guide", "block", beta,
                                 fall)
  target = np.asarray(target).reshape(N, K, B)
  r = raw.guide
  block2 = sum(g**i * r[2, i, 0] for i in range(K)) + g**K * beta * raw.ll_boot[0]
  np.testing.assert_allclose(target[1, 3, 0], r[1, 3, 0] + g * beta * block2, rtol=1e-5)
  np.testing.assert_allclose(target[0, 0, 1], r[0, 0, 1] + g * (r[0, 1, 1] + fall), rtol=1e-5)


@pytest.mark.parametrize("mode", ["constant", "block"])
def test_ll_returns_by_hand_at_the_goal(mode):
  """Envs 1 and 3 reach the goal, env 1 mid-block at (0, 1), env 3 at (1, 3), its block's last
  step; env 4 falls at (2, 0). With lambda = 1: 'terminal' ends the LL's return at the goal
  (no fall reward there); 'bootstrap' goes on from the value of the last observation, a held
  step's value mid-block and `ll_value_end` at a block's end, never the next episode's; the fall
  still ends env 4's."""
  raw = make_raw(8)
  success = np.zeros((N, K, B), bool)
  success[0, 1, 1] = success[1, 3, 3] = True
  g, fall = 0.5, -4.0
  ppo = PPOConfig(discount=g, gae_lambda=1.0)

  def target(goal):
    _, t = targets.ll_targets(to_block(raw, success), jnp.asarray(raw.ll_boot), ppo, "guide",
                              mode, 0.0, fall, goal)
    return np.asarray(t).reshape(N, K, B)

  r = raw.guide
  terminal, bootstrap = target("terminal"), target("bootstrap")
  np.testing.assert_allclose(terminal[0, 1, 1], r[0, 1, 1], rtol=1e-6)
  np.testing.assert_allclose(terminal[1, 3, 3], r[1, 3, 3], rtol=1e-6)
  np.testing.assert_allclose(bootstrap[0, 1, 1], r[0, 1, 1] + g * raw.value[0, 2, 1], rtol=1e-6)
  np.testing.assert_allclose(raw.value[0, 2, 1], raw.ll_end[0, 1])
  end = 0.0 if mode == "block" else g * raw.ll_end[1, 3]
  np.testing.assert_allclose(bootstrap[1, 3, 3], r[1, 3, 3] + end, rtol=1e-6)
  for t in (terminal, bootstrap):
    np.testing.assert_allclose(t[2, 0, 4], r[2, 0, 4] + fall, rtol=1e-6)
  np.testing.assert_allclose(bootstrap[0, 0, 1], r[0, 0, 1] + g * bootstrap[0, 1, 1], rtol=1e-6)
  with pytest.raises(ValueError, match="goal must be"):
    target("continue")


def test_hl_goal_reward_by_hand():
  """Env 1's episode reaches the goal mid-block 0, env 3's at block 1's last step: with lambda
  = 1 each of those blocks' targets gains the goal reward, the blocks before them gamma^H times
  it, and the return still ends at the goal; the metric's block rewards stay the task's."""
  raw = make_raw(10)
  success = np.zeros((N, K, B), bool)
  success[0, 1, 1] = success[1, 3, 3] = True
  g, bonus = 0.5, 8.0
  ppo = PPOConfig(discount=g, gae_lambda=1.0)
  block = to_block(raw, success)
  _, base = targets.hl_targets(block, jnp.asarray(raw.hl_boot), ppo)
  _, paid = targets.hl_targets(block, jnp.asarray(raw.hl_boot), ppo, bonus)
  gain = np.zeros((N, B))
  gain[0, 1] = gain[1, 3] = bonus
  gain[0, 3] = g * bonus
  np.testing.assert_allclose(np.asarray(paid) - np.asarray(base), gain, atol=1e-5)
  np.testing.assert_allclose(paid[0, 1], raw.task[0, :, 1].sum() + bonus, rtol=1e-6)
  np.testing.assert_allclose(targets.hl_rewards(block)[0], raw.task.sum(axis=1), rtol=1e-6)
