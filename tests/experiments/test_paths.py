"""experiments.paths: episodes against the trainer's own greedy rollout from the same resets,
the drawn path and arrows, the PNG, and the one-line errors.

One tiny population run of ball (the config of `tests/run/conftest.py`'s `population_source`,
so in one session its training step compiles once); `paths.play` compiles once for the two
members and every call here (2 episodes), and the trainer's rollout once more as a reference.
"""

from __future__ import annotations

import math
import os
import shutil

import imageio.v2 as imageio
import jax
import numpy as np
import pytest

from experiments import paths
from hrljax.envs.arena import make_layouts, wall_rects
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.hrl.rollout import Carry
from hrljax.policy import Policy, load_policy
from hrljax.run import loop, rundir
from hrljax.run.errors import cli
from tests.cli_errors import one_line_error
from tests.run.conftest import POPULATION_SEEDS as SEEDS
from tests.run.conftest import tiny_config

EPISODES = 2
KEY_SEED = 7


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> str:
  """A finished two-update HRL population run of ball, seeds `SEEDS`."""
  d = str(tmp_path_factory.mktemp("runs") / "hrl-ball-population")
  loop.train(tiny_config(seeds=SEEDS), d, log=lambda *_: None)
  return d


@pytest.fixture(scope="module")
def member_1(run_dir) -> Policy:
  """The run's member 1."""
  return load_policy(run_dir, member=1)


def _keys(policy: Policy) -> jax.Array:
  """The reset keys the CLI draws for `--episodes EPISODES --seed KEY_SEED`."""
  return paths.reset_keys(policy, KEY_SEED, EPISODES)


def _trainer_rollout(policy: Policy, keys: jax.Array):
  """The trainer's rollout (`hrljax.hrl.rollout`: blocks of k steps) as its evaluation runs it,
  without restarts, greedy at both levels, from the resets of `keys`: the `Block`s,
  [n_blocks, (k,) E, ...]. (Not `Trainer.evaluate_params` itself, which draws its resets from
  its own key.)"""
  cfg = policy.config
  trainer = loop.compiled(cfg).trainer
  rollout = trainer.eval_rollout

  def run(hl, ll, keys):
    env = jax.vmap(trainer.eval_env.reset)(keys)
    key = jax.random.PRNGKey(0)  # unused: greedy
    carry = Carry(env=env, decision=rollout.decide(hl, env, key, deterministic=True), rng=key)
    return rollout.run(hl, ll, carry, cfg.eval_blocks, deterministic=True, restart=False)[1]

  return jax.tree.map(np.asarray, jax.jit(run)(policy.hl_params, policy.ll_params, keys))


def test_episodes_are_the_trainers_greedy_rollout_and_are_drawn(member_1):
  policy = member_1
  keys = _keys(policy)
  eps = paths.play(policy, keys)
  ref = _trainer_rollout(policy, keys)
  k = policy.config.k
  for e, ep in enumerate(eps):
    valid = ref.ll.valid[:, :, e].reshape(-1)
    started = ref.ll.valid[:, 0, e]
    assert ep.steps == valid.sum() and ep.steps > 0
    np.testing.assert_allclose(ep.path[0], ref.decision.start_pos[0, e], atol=1e-6)
    np.testing.assert_allclose(ep.path[1:], ref.ll.pos[:, :, e].reshape(-1, 2)[valid], atol=1e-5)
    assert len(ep.subgoals) == math.ceil(ep.steps / k)
    np.testing.assert_array_equal(ep.subgoals, ref.decision.subgoal[started, e])
    np.testing.assert_allclose(ep.block_starts, ref.decision.start_pos[started, e], atol=1e-5)
    assert ep.episode_return == pytest.approx(float(ref.ll.task_reward[:, :, e].sum()), abs=1e-4)
    assert ep.success == bool(ref.ll.success[:, :, e].any())
    assert ep.subgoal_counts.sum() == len(ep.subgoals)

  assert len({ep.layout for ep in eps}) == EPISODES
  fig = paths.figure([(f"member 1 (seed {SEEDS[1]})", eps)], policy.config.env.arena, "title")
  for ax, ep in zip(fig.axes, eps):  # the last axes is the colour bar
    (line,) = ax.collections[:1]
    segments = np.array(line.get_segments())
    np.testing.assert_allclose(segments[:, 0], ep.path[:-1], atol=1e-6)
    np.testing.assert_allclose(segments[:, 1], ep.path[1:], atol=1e-6)
    (quiver,) = [c for c in ax.collections if c is not line]
    np.testing.assert_allclose(quiver.get_offsets(), ep.block_starts, atol=1e-6)
    np.testing.assert_allclose(np.stack([quiver.U, quiver.V], -1),
                               paths.ARROW_M * SUBGOAL_DIRECTIONS[ep.subgoals], atol=1e-6)
    outcome = "success" if ep.success else "no success"
    assert ax.get_title().startswith(f"member 1 (seed {SEEDS[1]}), layout {ep.layout}: {outcome}")
    assert f"return {ep.episode_return:.2f}, {ep.steps} steps" in ax.get_title()


def _arrow_pixels(png: str) -> int:
  """Pixels of the subgoal arrows' magenta (nothing else drawn is purple)."""
  image = imageio.imread(png)[..., :3].astype(int)
  r, g, b = image[..., 0], image[..., 1], image[..., 2]
  return int(((r > 150) & (b > 150) & (g < 0.5 * np.minimum(r, b))).sum())


def test_cli_draws_a_row_per_member_and_prints_each_episode(run_dir, member_1, capsys):
  argv = [run_dir, "--all-members", "--episodes", str(EPISODES), "--seed", str(KEY_SEED)]
  assert cli(paths.main, argv) == 0
  lines = capsys.readouterr().out.splitlines()
  out = os.path.join(run_dir, "paths.png")
  assert lines[-1] == out and len(lines) == len(SEEDS) * EPISODES + 1
  ep = paths.play(member_1, _keys(member_1))[0]
  assert lines[EPISODES] == paths.describe(f"member 1 (seed {SEEDS[1]})", 0, ep, hierarchical=True)
  assert lines[EPISODES].endswith(" ".join(map(str, ep.subgoal_counts)))
  assert os.path.getsize(out) > 20_000 and _arrow_pixels(out) > 100
  assert not [f for f in os.listdir(run_dir) if ".tmp" in f]  # the temporary file is gone


def test_cli_plays_the_fresh_pool_on_request(run_dir, member_1, tmp_path, capsys):
  out = str(tmp_path / "fresh.png")
  argv = [run_dir, "--member", "1", "--episodes", str(EPISODES), "--seed", str(KEY_SEED),
          "--layouts", "fresh", "--out", out]
  assert cli(paths.main, argv) == 0
  lines = capsys.readouterr().out.splitlines()
  keys = paths.reset_keys(member_1, KEY_SEED, EPISODES, "fresh")
  eps = paths.play(member_1, keys, "fresh")
  label = f"member 1 (seed {SEEDS[1]})"
  assert lines == [paths.describe(label, e, ep, True) for e, ep in enumerate(eps)] + [out]
  arena = member_1.config.env.arena
  fresh, held_out = make_layouts(arena, "fresh"), make_layouts(arena, "eval")
  rects = lambda pool, i: np.asarray(wall_rects(jax.tree.map(lambda x: x[i], pool), arena))
  for ep in eps:  # drawn with the fresh pool's walls, which are not the held-out pool's
    np.testing.assert_allclose(ep.walls, rects(fresh, ep.layout), atol=1e-6)
    assert not np.allclose(ep.walls, rects(held_out, ep.layout))
  assert len({ep.layout for ep in eps}) == EPISODES and os.path.getsize(out) > 20_000


def test_default_out_names_the_member_of_a_population():
  assert paths.default_out("r", 0, 1) == os.path.join("r", "paths.png")
  assert paths.default_out("r", 2, 3) == os.path.join("r", "paths-member2.png")
  assert paths.default_out("r", None, 3) == os.path.join("r", "paths.png")


def _trace(pos, new_block, subgoal, alive, success, reward, end_pos) -> paths.Trace:
  """A trace of one episode (E = 1) from per-step lists."""
  col = lambda x, dt: np.asarray(x, dt)[:, None]
  steps = paths.Step(pos=np.asarray(pos, np.float32)[:, None], subgoal=col(subgoal, np.int32),
                     new_block=col(new_block, bool), alive=col(alive, bool),
                     reward=col(reward, np.float32), success=col(success, bool))
  return paths.Trace(steps=steps, layout=np.zeros(1, np.int32),
                     end_pos=np.asarray([end_pos], np.float32))


def test_an_episode_ends_at_its_last_alive_step_and_flat_agents_get_no_arrows():
  # k = 2: blocks start at steps 0 and 2; the episode ends (at the goal) on step 2, so step 3
  # (past the end) counts nowhere.
  trace = _trace(pos=[[0, 0], [1, 0], [2, 0], [9, 9]], new_block=[1, 0, 1, 0],
                 subgoal=[0, 0, 2, 2], alive=[1, 1, 1, 0], success=[0, 0, 1, 0],
                 reward=[1.0, 2.0, 3.0, 100.0], end_pos=[3, 0.5])
  arena = tiny_config().env.arena
  pool = make_layouts(arena, "eval")
  (ep,) = paths.episodes(trace, pool, arena, hierarchical=True)
  np.testing.assert_array_equal(ep.path, [[0, 0], [1, 0], [2, 0], [3, 0.5]])
  np.testing.assert_array_equal(ep.block_starts, [[0, 0], [2, 0]])
  assert ep.subgoals.tolist() == [0, 2] and ep.subgoal_counts.tolist() == [1, 0, 1, 0, 0, 0, 0, 0]
  assert ep.steps == 3 and ep.success and ep.episode_return == 6.0
  assert ep.walls.shape == (arena.n_walls, 4)
  (flat,) = paths.episodes(trace, pool, arena, hierarchical=False)
  assert len(flat.subgoals) == 0 and flat.block_starts.shape == (0, 2)
  fig = paths.figure([("member 0 (seed 0)", [flat])], arena, "flat")
  assert len(fig.axes[0].collections) == 1  # the path, no quiver
  assert fig.axes[0].get_title().startswith("member 0 (seed 0), layout 0: success")
  assert "no subgoals (flat agent)" in paths.describe("m", 0, flat, hierarchical=False)


def _error(argv, capsys) -> str:
  return one_line_error(paths.main, argv, capsys)


def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, capsys):
  assert "is not a run directory" in _error([str(tmp_path)], capsys)
  assert "unknown layout pool 'test'; valid pools: train, eval, fresh" in _error(
      [run_dir, "--layouts", "test"], capsys)
  empty = tmp_path / "no-checkpoint"
  empty.mkdir()
  shutil.copy(os.path.join(run_dir, rundir.CONFIG_FILE), empty)
  assert "holds no checkpoint yet" in _error([str(empty)], capsys)
  assert "member 2 does not exist" in _error([run_dir, "--member", "2"], capsys)
  assert "--episodes must be at least 1" in _error([run_dir, "--episodes", "0"], capsys)
