"""The training loop's run directory: files, exact resume, refusals."""

import json
import os
import shutil

import jax
import numpy as np
import pytest

from hrljax.hrl.train import make_train
from hrljax.run import checkpoint, loop, metrics
from hrljax.run.errors import UserError

from tests.run.conftest import tiny_config


def _leaves_equal(a, b) -> bool:
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y))
                                    for x, y in zip(la, lb))


def _restore(run_dir, cfg):
  return checkpoint.restore(os.path.join(run_dir, loop.CHECKPOINT_DIR),
                            checkpoint.like(make_train(cfg)))


def test_run_directory_holds_everything(source_run):
  for name in ("config.json", "metrics.jsonl", "learning_curve.png", "summary.json"):
    assert os.path.getsize(os.path.join(source_run, name)) > 0, name
  assert os.listdir(os.path.join(source_run, "tensorboard"))
  assert checkpoint.latest_update(os.path.join(source_run, loop.CHECKPOINT_DIR)) == 2
  records = metrics.read(source_run)
  assert [r["update"] for r in records if r["kind"] == "train"] == [1, 2]
  assert [r["update"] for r in records if r["kind"] == "eval"] == [0, 1, 2]
  train = [r for r in records if r["kind"] == "train"]
  assert all(np.isfinite(r["ll/total"]) and r["steps_per_sec"] > 0 for r in train)
  assert all(r["env_steps"] == 80 * r["update"] for r in records)
  summary = json.load(open(os.path.join(source_run, "summary.json")))
  assert summary["env_steps"] == 160 and summary["complete"]
  assert 0.0 <= summary["final_eval"]["success"] <= 1.0


def test_resume_continues_exactly(tmp_path, source_run):
  """Two updates, stop, resume for two more (evaluating half as often) == four updates in one
  go."""
  cfg4 = tiny_config(total_steps=320)
  straight = str(tmp_path / "straight")
  loop.train(cfg4, straight, log=lambda *_: None)
  split = str(tmp_path / "split")
  loop.train(tiny_config(), split, log=lambda *_: None)
  messages = []
  loop.train(tiny_config(total_steps=320, eval_every=2), split, log=messages.append)
  assert any("resuming" in m for m in messages)
  a, b = _restore(straight, cfg4), _restore(split, cfg4)
  assert int(a.update) == int(b.update) == 4
  assert _leaves_equal(a, b)
  updates = [r["update"] for r in metrics.read(split) if r["kind"] == "train"]
  assert updates == [1, 2, 3, 4]
  assert [r["update"] for r in metrics.read(split) if r["kind"] == "eval"] == [0, 1, 2, 4]


def test_resume_refuses_another_config(source_run):
  with pytest.raises(UserError, match="seed"):
    loop.prepare_run_dir(source_run, tiny_config(seed=5))


def test_refuses_a_directory_that_is_not_a_run(tmp_path):
  (tmp_path / "notes.txt").write_text("mine")
  with pytest.raises(UserError, match="not a run directory"):
    loop.prepare_run_dir(str(tmp_path), tiny_config())
  assert (tmp_path / "notes.txt").read_text() == "mine"


def test_load_policy_acts_like_the_checkpoint(source_run):
  import hrljax
  from hrljax.envs import make_env
  policy = hrljax.load_policy(source_run)
  saved = _restore(source_run, policy.config)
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
  shutil.copytree(source_run, copy, ignore=shutil.ignore_patterns(loop.CHECKPOINT_DIR))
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
  assert checkpoint.latest_update(os.path.join(copy, loop.CHECKPOINT_DIR)) == 2
