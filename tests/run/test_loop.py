"""The training loop's run directory: files, exact resume, refusals."""

import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.hrl import population
from hrljax.hrl.trainer import make_train
from hrljax.run import checkpoint, loop, metrics, rundir
from hrljax.run.errors import UserError

from tests.run.conftest import tiny_config


def _leaves_equal(a, b) -> bool:
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y))
                                    for x, y in zip(la, lb))


def _restore(run_dir, cfg):
  return checkpoint.restore(os.path.join(run_dir, rundir.CHECKPOINT_DIR),
                            checkpoint.like(make_train(cfg).init_levels, cfg.population_size))


def test_run_directory_holds_everything(source_run):
  for name in ("config.json", "metrics.jsonl", "learning_curve.png", "summary.json"):
    assert os.path.getsize(os.path.join(source_run, name)) > 0, name
  assert os.listdir(os.path.join(source_run, "tensorboard"))
  assert checkpoint.latest_update(os.path.join(source_run, rundir.CHECKPOINT_DIR)) == 2
  records = metrics.read(source_run)
  assert [r["update"] for r in records if r["kind"] == "train"] == [1, 2]
  assert [r["update"] for r in records if r["kind"] == "eval"] == [0, 1, 2]
  train = [r for r in records if r["kind"] == "train"]
  assert all(np.isfinite(r["ll/total"]) and r["steps_per_sec"] > 0 for r in train)
  assert all(r["env_steps"] == 80 * r["update"] for r in records)
  summary = json.load(open(os.path.join(source_run, "summary.json")))
  assert summary["env_steps"] == 160 and summary["complete"]
  assert summary["host"]["versions"]["jax"] == jax.__version__  # where it ran
  spent = summary["seconds"]  # where the wall time went: 3 evaluations, 2 checkpoints
  assert spent["evaluations_count"] == 3 and min(spent.values()) >= 0
  assert all(spent[k] > 0 for k in ("compile", "updates", "first_update", "evaluations",
                                    "checkpoints"))
  assert sum(v for k, v in spent.items() if k != "evaluations_count") == pytest.approx(
      summary["wall_seconds"])
  last = [r for r in records if r["kind"] == "eval"][-1]
  assert summary["final_eval"] == {k: v for k, v in last.items()
                                   if k not in ("kind", "update", "env_steps", "member")}


@pytest.mark.parametrize("seeds", [(), (0, 3)], ids=["single", "population"])
def test_resume_continues_exactly(tmp_path, source_run, seeds):
  """Two updates, stop, resume for two more (evaluating half as often) == four updates in one
  go, for a single seed and for a population."""
  cfg4 = tiny_config(total_steps=320, seeds=seeds)
  straight = str(tmp_path / "straight")
  loop.train(cfg4, straight, log=lambda *_: None)
  split = str(tmp_path / "split")
  loop.train(tiny_config(seeds=seeds), split, log=lambda *_: None)
  messages = []
  loop.train(tiny_config(total_steps=320, eval_every=2, seeds=seeds), split,
             log=messages.append)
  assert any("resuming" in m for m in messages)
  a, b = _restore(straight, cfg4), _restore(split, cfg4)
  assert int(a.update) == int(b.update) == 4
  assert _leaves_equal(a, b)
  for i in range(cfg4.population_size):
    records = [r for r in metrics.read(split) if metrics.member_of(r) == i]
    assert [r["update"] for r in records if r["kind"] == "train"] == [1, 2, 3, 4]
    assert [r["update"] for r in records if r["kind"] == "eval"] == [0, 1, 2, 4]


def test_resume_refuses_another_config(source_run):
  with pytest.raises(UserError, match="seed"):
    rundir.prepare_run_dir(source_run, tiny_config(seed=5))


def test_refuses_a_directory_that_is_not_a_run(tmp_path):
  (tmp_path / "notes.txt").write_text("mine")
  with pytest.raises(UserError, match="not a run directory"):
    rundir.prepare_run_dir(str(tmp_path), tiny_config())
  assert (tmp_path / "notes.txt").read_text() == "mine"


def test_load_policy_acts_like_the_checkpoint(source_run):
  import hrljax
  from hrljax.envs import make_env
  policy = hrljax.load_policy(source_run)
  saved = population.member(_restore(source_run, policy.config).replace(update=None), 0)
  assert _leaves_equal(policy.hl_params, saved.hl.params)
  assert _leaves_equal(policy.ll_params, saved.ll.params)
  env = make_env(policy.config.body, layouts="eval", config=policy.config.env)
  state = jax.jit(env.reset)(jax.random.PRNGKey(0))
  carry = policy.initial_carry()
  steps = []
  for i in range(policy.config.k + 1):
    action, carry = policy.act(state.obs, jax.random.PRNGKey(i), carry)
    steps.append(int(carry.step_in_block))
    assert action.shape == (env.action_size,) and np.all(np.abs(np.asarray(action)) <= 1)
  assert steps == [1, 2, 3, 4, 0, 1]


def test_refuses_to_restart_a_run_whose_checkpoints_are_gone(tmp_path, source_run):
  """A run folder copied without its checkpoints (as results/ keeps them) is not silently
  trained over from update 0: the loop refuses before compiling, and its metrics and config
  (asked here for a longer run) stay as they were."""
  copy = str(tmp_path / "copied")
  shutil.copytree(source_run, copy, ignore=shutil.ignore_patterns(rundir.CHECKPOINT_DIR))
  names = ("metrics.jsonl", "config.json")
  before = {n: open(os.path.join(copy, n)).read() for n in names}
  with pytest.raises(UserError, match="metrics up to update 2 but no checkpoint"):
    loop.train(tiny_config(total_steps=320), copy, log=lambda *_: None)
  assert {n: open(os.path.join(copy, n)).read() for n in names} == before


def test_asking_again_for_a_finished_run_changes_nothing(tmp_path, source_run):
  """Running a complete run again (as a rerun study script does) trains no further and leaves
  every file it wrote as it was, its summary's final evaluation and timings included."""
  copy = str(tmp_path / "again")
  shutil.copytree(source_run, copy)
  names = ("metrics.jsonl", "summary.json", "learning_curve.png")
  before = {n: open(os.path.join(copy, n), "rb").read() for n in names}
  messages = []
  summary = loop.train(tiny_config(), copy, log=messages.append)
  assert any("is complete" in m for m in messages)
  assert summary == json.loads(before["summary.json"])
  assert summary["final_eval"] and summary["complete"]
  assert {n: open(os.path.join(copy, n), "rb").read() for n in names} == before
  assert checkpoint.latest_update(os.path.join(copy, rundir.CHECKPOINT_DIR)) == 2


def test_population_run_directory(population_source):
  """A population's metrics carry each member's records; its summary has every member and the
  aggregate over them, computed from those records."""
  records = metrics.read(population_source)
  assert metrics.members(records) == [0, 1]
  for i in range(2):
    assert [r["update"] for r in metrics.evals(records, i)] == [0, 1, 2]
  assert sorted(os.listdir(os.path.join(population_source, "tensorboard"))) == [
      "member-0", "member-1"]
  summary = json.load(open(os.path.join(population_source, rundir.SUMMARY_FILE)))
  assert summary["seeds"] == [0, 3] and summary["population_env_steps"] == 2 * 160
  finals = [metrics.evals(records, i)[-1] for i in range(2)]
  for row, last in zip(summary["members"], finals):
    assert row["final_eval"]["success"] == last["success"]
    assert row["final_eval"]["return"] == last["return"]
  agg = summary["aggregate"]["final_return"]
  assert agg["mean"] == pytest.approx(np.mean([r["return"] for r in finals]))
  assert agg["min"] == min(r["return"] for r in finals)
  assert summary["final_eval"]["return"] == pytest.approx(agg["mean"])
  x = summary["aggregate"]["final_x_reached"]
  assert x["max"] == max(r["x_reached"] for r in finals)
  assert x["mean"] == pytest.approx(np.mean([r["x_reached"] for r in finals]))


def test_load_policy_member(population_source):
  import hrljax
  a, b = hrljax.load_policy(population_source, member=0), hrljax.load_policy(population_source,
                                                                             member=1)
  assert (a.seed, b.seed) == (0, 3)
  assert not _leaves_equal(a.ll_params.nets, b.ll_params.nets)
  with pytest.raises(UserError, match="member 2 does not exist"):
    hrljax.load_policy(population_source, member=2)


def test_evaluation_records_what_the_hl_asked_for(source_run):
  """The held-out evaluation's subgoal histogram counts one decision per block an episode ran
  (episodes start at a block boundary, so ceil(length / k) blocks), and the metrics record the
  same evaluation's shares, their entropy, the non-east share and the share of blocks that
  asked for the scripted HL's subgoal."""
  cfg = tiny_config()
  fns = loop.compiled(cfg)
  saved = _restore(source_run, cfg)
  u = int(saved.update)
  keys = jax.vmap(jax.random.fold_in, in_axes=(0, None))(
      loop.member_keys(cfg.member_seeds, loop.EVAL_KEY_OFFSET), u)
  ev = jax.device_get(fns.evaluate(saved.hl.params, saved.ll.params, keys))
  counts = ev.subgoal_counts[0]
  np.testing.assert_array_equal(counts.sum(-1), np.ceil(ev.length[0] / cfg.k))
  assert np.all(ev.x_reached[0] > -10) and np.all(np.isfinite(ev.guide_per_block[0]))
  record = [r for r in metrics.read(source_run) if r["kind"] == "eval"][-1]
  share = counts.sum(0) / counts.sum()
  np.testing.assert_allclose([record[f"subgoal_{j}"] for j in range(8)], share, atol=1e-6)
  assert record["non_east_share"] == pytest.approx(1 - share[[7, 0, 1]].sum())
  assert np.all(ev.rule_blocks[0] <= counts.sum(-1))
  assert record["rule_agreement"] == pytest.approx(ev.rule_blocks[0].sum() / counts.sum())
  p = share[share > 0]
  assert record["subgoal_entropy"] == pytest.approx(-np.sum(p * np.log(p)))
  assert record["x_reached"] == pytest.approx(float(np.mean(ev.x_reached[0])))
  assert record["fall_share"] == 0.0 and not np.any(ev.fell)  # a ball has no bounds to leave


def test_an_episode_ended_by_a_fall_is_told_from_success_time_limit_and_instability():
  """Four envs, two blocks of two steps: env 0 falls on step 3 (and a later step, no longer
  valid, is flagged terminated too), env 1 succeeds, env 2 runs to its time limit, env 3's
  physics went unstable."""
  from types import SimpleNamespace
  from hrljax.hrl.trainer import ended_by_fall
  shape = (2, 2, 4)
  flag = lambda *cells: np.isin(np.arange(16).reshape(shape), cells)
  s = SimpleNamespace(terminated=jnp.asarray(flag(8, 12, 5, 15)), success=jnp.asarray(flag(5)),
                      unstable=jnp.asarray(flag(15)),
                      valid=jnp.asarray(~flag(12, 9, 13)))  # env 0 after step 3, env 1 after 2
  np.testing.assert_array_equal(ended_by_fall(s), [True, False, False, False])
