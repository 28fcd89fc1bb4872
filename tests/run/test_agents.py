"""The paper's baselines train through the same loop: flat, flat-minimap and hrl-noguide, and a
flat run finetunes on a damaged body (`make transfer ... AGENT=flat`)."""

import json
import os

import jax
import numpy as np
import pytest

from hrljax import transfer
from hrljax.policy import load_policy
from hrljax.run import loop
from hrljax.run.errors import cli

from tests.run.conftest import tiny_config


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
  root = tmp_path_factory.mktemp("agents")
  out = {}
  for agent in ("flat", "flat-minimap", "hrl-noguide"):
    out[agent] = str(root / agent)
    loop.train(tiny_config(agent=agent), out[agent], log=lambda *_: None)
  return out


@pytest.mark.parametrize("agent", ["flat", "flat-minimap", "hrl-noguide"])
def test_baseline_trains_and_acts(runs, agent):
  summary = json.load(open(os.path.join(runs[agent], loop.SUMMARY_FILE)))
  assert summary["env_steps"] == 160 and summary["complete"]
  policy = load_policy(runs[agent])
  assert (policy.hl_params is None) == (agent != "hrl-noguide")
  assert policy.config.ll_reward == "task"
  minimap_in = policy.ll_params.normalizer.mean.minimap.shape
  assert minimap_in == ((24, 64) if agent == "flat-minimap" else (1, 1))
  from hrljax.envs import make_env
  env = make_env(policy.config.body, config=policy.config.env)
  obs = jax.jit(env.reset)(jax.random.PRNGKey(0)).obs
  action, _ = policy.act(obs, jax.random.PRNGKey(1), policy.initial_carry())
  assert action.shape == (env.action_size,) and np.all(np.isfinite(np.asarray(action)))


def test_flat_run_finetunes_on_the_damaged_ball(runs, tmp_path):
  run_dir = str(tmp_path / "flat-damaged")
  argv = ["--src", "ball", "--dst", "damaged-ball", "--agent", "flat", "--ckpt", runs["flat"],
          "--run", run_dir]
  assert cli(transfer.main, argv) == 0
  info = json.load(open(os.path.join(run_dir, loop.SOURCE_FILE)))
  assert info["ll"] == "finetune" and info["hl"] is None
  src, dst = load_policy(runs["flat"]), load_policy(run_dir)
  assert dst.config.body == "damaged-ball" and dst.hl_params is None
  leaves = lambda p: [np.asarray(x) for x in jax.tree.leaves(p)]
  assert [x.shape for x in leaves(src.ll_params)] == [x.shape for x in leaves(dst.ll_params)]
  assert any(not np.array_equal(a, b) for a, b in zip(leaves(src.ll_params.nets),
                                                      leaves(dst.ll_params.nets)))
