"""The paper's baselines: a flat run trains through the loop, loads and acts, and finetunes on a
damaged body (`make transfer ... AGENT=flat`); flat-minimap's LL sees the minimap and
hrl-noguide's LL learns from the task reward (checked on the trainer, which is all the loop hands
them: the loop's path is the flat run's or the HRL runs' of the other tests)."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax import transfer
from hrljax.envs import make_env
from hrljax.hrl.trainer import make_train
from hrljax.policy import load_policy
from hrljax.run import loop, rundir, source
from hrljax.run.errors import cli

from tests.run.conftest import tiny_config


@pytest.fixture(scope="module")
def flat_run(tmp_path_factory) -> str:
  run_dir = str(tmp_path_factory.mktemp("agents") / "flat")
  loop.train(tiny_config(agent="flat"), run_dir, log=lambda *_: None)
  return run_dir


@pytest.fixture(scope="module")
def first_obs():
  """The first observation of the tiny config's ball."""
  cfg = tiny_config()
  env = make_env(cfg.body, config=cfg.env)
  return env, jax.jit(env.reset)(jax.random.PRNGKey(0)).obs


def test_flat_run_trains_loads_and_acts(flat_run, first_obs):
  summary = json.load(open(os.path.join(flat_run, rundir.SUMMARY_FILE)))
  assert summary["env_steps"] == 160 and summary["complete"]
  policy = load_policy(flat_run)
  assert policy.hl_params is None and policy.config.agent_spec.ll_reward == "task"
  assert policy.ll_params.normalizer.mean.minimap.shape == (1, 1)  # no minimap input
  env, obs = first_obs
  action, _ = policy.act(obs, jax.random.PRNGKey(1), policy.initial_carry())
  assert action.shape == (env.action_size,) and np.all(np.isfinite(np.asarray(action)))


@pytest.mark.parametrize("agent, minimap, hierarchical, reward", [
    ("flat", (1, 1), False, "task"),
    ("flat-minimap", (24, 64), False, "task"),
    ("hrl-noguide", (1, 1), True, "task"),
    ("hrl", (1, 1), True, "guide"),
    ("hrl-scripted", (1, 1), True, "guide"),
], ids=["flat", "flat-minimap", "hrl-noguide", "hrl", "hrl-scripted"])
def test_each_agent_builds_its_levels(first_obs, agent, minimap, hierarchical, reward):
  env, obs = first_obs
  cfg = tiny_config(agent=agent)
  trainer = make_train(cfg)
  spec = cfg.agent_spec
  assert spec.hierarchical == hierarchical and spec.ll_reward == reward
  assert spec.hl_scripted == (agent == "hrl-scripted")
  assert trainer.actor.low.with_minimap == spec.ll_minimap == (agent == "flat-minimap")
  x = trainer.actor.ll_input(obs, jnp.int32(2))
  np.testing.assert_array_equal(x.minimap, obs.minimap if agent == "flat-minimap"
                                else np.zeros((1, 1), np.float32))
  ll = trainer.actor.low.init(jax.random.PRNGKey(0), x)
  assert ll.normalizer.mean.minimap.shape == minimap
  raw, action, logp, value = trainer.actor.low.act(ll, x, jax.random.PRNGKey(1))
  assert action.shape == (env.action_size,)
  assert np.all(np.isfinite([*np.asarray(action), float(logp), float(value)]))


def test_flat_run_finetunes_on_the_damaged_ball(flat_run, tmp_path):
  run_dir = str(tmp_path / "flat-damaged")
  argv = ["--src", "ball", "--dst", "damaged-ball", "--agent", "flat", "--ckpt", flat_run,
          "--run", run_dir]
  assert cli(transfer.main, argv) == 0
  info = json.load(open(os.path.join(run_dir, source.SOURCE_FILE)))
  assert info["ll"] == "finetune" and info["hl"] is None
  src, dst = load_policy(flat_run), load_policy(run_dir)
  assert dst.config.body == "damaged-ball" and dst.hl_params is None
  leaves = lambda p: [np.asarray(x) for x in jax.tree.leaves(p)]
  assert [x.shape for x in leaves(src.ll_params)] == [x.shape for x in leaves(dst.ll_params)]
  assert any(not np.array_equal(a, b) for a, b in zip(leaves(src.ll_params.nets),
                                                      leaves(dst.ll_params.nets)))
