"""Non-finite numbers in training: physics that blows up is reset, counted and never observed;
an update that turns non-finite is skipped, counted and leaves its level as it was."""

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.hrl import population
from hrljax.hrl.trainer import _zero_terms, make_train
from hrljax.run import loop

from tests.run.conftest import tiny_config


class BlowUp:
  """A `CorridorEnv.substeps` whose result goes non-finite (qpos +inf, qvel NaN) in every env
  at y > 0 whose episode has run more than `after_s` seconds: the test-only fault hook."""

  def __init__(self, substeps, after_s: float):
    self.substeps, self.after_s = substeps, after_s

  def __call__(self, d):
    d = self.substeps(d)
    bad = (d.time > self.after_s) & (d.qpos[1] > 0)
    return d.replace(qpos=jnp.where(bad, jnp.inf, d.qpos), qvel=jnp.where(bad, jnp.nan, d.qvel))


def _nonfinite(tree) -> list[str]:
  """The paths of `tree`'s floating-point leaves that hold a NaN or an infinity."""
  return [jax.tree_util.keystr(p) for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]
          if np.issubdtype(np.asarray(x).dtype, np.floating) and not np.isfinite(x).all()]


def _finite(tree) -> bool:
  return not _nonfinite(tree)


def _fresh_state(cfg):
  """Member 0 of a fresh population state of `cfg` (the suite's compiled `init`)."""
  return loop.compiled(cfg).init(loop.member_keys(cfg.member_seeds), None, None)


def test_blown_up_physics_is_reset_counted_and_never_observed():
  """Envs whose physics goes to inf/NaN mid-block (after 0.3 s) end their episode there with
  a zero reward, are held to the block's end and restarted; the update counts them
  (`unstable_resets`), and every input the networks saw is finite and bounded."""
  cfg = tiny_config()
  trainer = make_train(cfg)
  trainer.env.substeps = BlowUp(trainer.env.substeps, after_s=0.3)
  state = population.member(_fresh_state(cfg).replace(update=None), 0)
  run = jax.jit(lambda hl, ll, c: trainer.rollout.run(hl, ll, c, cfg.blocks_per_rollout))
  carry, blocks = jax.device_get(run(state.hl.params, state.ll.params, state.carry))
  s = blocks.ll
  hit = s.unstable.sum()
  assert hit >= 1
  assert float(trainer._metrics(blocks, _zero_terms(), _zero_terms(), jnp.zeros(()))
               .unstable_resets) == hit
  assert np.all(s.terminated[s.unstable]) and np.all(s.task_reward[s.unstable] == 0)
  block, step, env = np.nonzero(s.unstable)
  for b, t, e in zip(block, step, env):
    assert not s.valid[b, t + 1:, e].any()  # held until the block ends
    assert carry.env.info.step[e] == 0 or b < cfg.blocks_per_rollout - 1  # then restarted
  seen = (s.inp, s.value, s.logp, blocks.decision, blocks.ll_value_end, blocks.hl_value_end)
  assert _nonfinite(seen) == []
  # A staggered first episode's return is NaN by design (rollout.start); nothing else is.
  assert _nonfinite(carry) in ([], [".env.info.episode_return"])
  assert max(float(np.abs(x).max()) for x in jax.tree.leaves(s.inp)) < 1e4


def poisoned(state):
  """`state` with every member's first LL weight array all NaN (a non-finite loss and
  gradient follow)."""
  leaves, tree = jax.tree.flatten(state.ll.params.nets)
  leaves[0] = jnp.full_like(leaves[0], jnp.nan)
  nets = jax.tree.unflatten(tree, leaves)
  return state.replace(ll=state.ll.replace(params=state.ll.params.replace(nets=nets)))


def test_a_nonfinite_update_is_skipped_and_counted():
  """With NaN LL weights (so NaN actions, physics and loss) the LL's update is skipped and
  counted, its state coming back bitwise as it went in, while the HL (finite) trains on;
  the blown-up envs are counted too."""
  cfg = tiny_config()
  state = poisoned(_fresh_state(cfg))
  ll_in, hl_in = jax.tree.map(np.array, (state.ll, state.hl))  # copies: `update` donates
  new, m = jax.device_get(loop.compiled(cfg).update(state))
  np.testing.assert_array_equal(m.skipped_updates, [1.0])
  assert m.unstable_resets[0] > 0 and not np.isfinite(m.ll.total[0])
  for a, b in zip(jax.tree.leaves(new.ll), jax.tree.leaves(ll_in)):
    np.testing.assert_array_equal(a, b)
  assert _finite(new.hl) and not all(np.array_equal(a, b) for a, b in
                                     zip(jax.tree.leaves(new.hl), jax.tree.leaves(hl_in)))
