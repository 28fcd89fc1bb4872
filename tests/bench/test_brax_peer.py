"""The Brax adapter on our env, and the jax `device_put_replicated` shim Brax's PPO needs."""

import fcntl
import functools
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as brax_ppo

from hrljax.bench.brax_peer import (BRAX_PMAP_AXIS, WARMUP_EPOCHS, BraxCorridor,
                                    brax_kwargs, compile_ahead, device_put_replicated,
                                    device_put_replicated_shim, env_steps_per_update,
                                    run_brax_ppo)
from hrljax.envs import make_config, make_env
from hrljax.hrl.config import TrainConfig


def test_shim_replicates_and_leaves_jax_untouched():
  had = hasattr(jax, "device_put_replicated")
  tree = {"w": jnp.arange(6.0).reshape(2, 3), "n": 7}
  with device_put_replicated_shim():
    out = jax.device_put_replicated(tree, jax.local_devices()[:1])
  assert hasattr(jax, "device_put_replicated") == had
  assert out["w"].shape == (1, 2, 3) and out["n"].shape == (1,)
  np.testing.assert_array_equal(out["w"][0], tree["w"])
  assert int(out["n"][0]) == 7
  # Named like Brax's pmap axis: the replicas have the sharding of that pmap's outputs.
  assert out["w"].sharding.mesh.axis_names == (BRAX_PMAP_AXIS,) == (brax_ppo._PMAP_AXIS_NAME,)


def test_replicates_over_two_devices():
  """In a fresh process with two CPU devices: one copy per device, along the leading axis."""
  code = textwrap.dedent("""
      import jax, jax.numpy as jnp, numpy as np
      from hrljax.bench.brax_peer import device_put_replicated
      devices = jax.local_devices()
      assert len(devices) == 2, devices
      out = device_put_replicated({"x": jnp.arange(3.0)}, devices)["x"]
      assert out.shape == (2, 3), out.shape
      np.testing.assert_array_equal(np.asarray(out), [[0, 1, 2], [0, 1, 2]])
      assert [s.device for s in out.addressable_shards] == devices
      assert all(s.data.shape == (1, 3) for s in out.addressable_shards)
      # What Brax does next: pmap over the replicas.
      np.testing.assert_array_equal(np.asarray(jax.pmap(lambda v: v * 2)(out)), 2 * np.asarray(out))
      print("ok")
  """)
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
             JAX_PLATFORMS="cpu")
  done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                        timeout=120)
  assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


def test_brax_kwargs_match_our_ll():
  cfg = TrainConfig(num_envs=64)
  kw = brax_kwargs(cfg)
  assert kw["unroll_length"] == cfg.unroll_length == 40
  assert kw["batch_size"] * kw["num_minibatches"] == cfg.num_envs
  assert kw["num_minibatches"] == cfg.ll.num_minibatches
  assert kw["num_updates_per_batch"] == cfg.ll.update_epochs
  # One Brax training step consumes the env steps of one of our updates.
  assert kw["batch_size"] * kw["unroll_length"] * kw["num_minibatches"] == cfg.steps_per_update
  net = kw["network_factory"].keywords
  assert net["policy_hidden_layer_sizes"] == cfg.net.head_hidden
  assert net["value_hidden_layer_sizes"] == cfg.net.head_hidden


@pytest.fixture(scope="module")
def rollout():
  """Reset 4 envs, then 3 steps of the adapter with time_limit=2, all in one jit (one compile)."""
  env = make_env("ball", config=make_config("short", time_limit=2))
  brax_env = BraxCorridor(env)

  def run(key):
    s0 = brax_env.reset(jax.random.split(key, 4))

    def body(s, _):
      s = brax_env.step(s, jnp.full((4, brax_env.action_size), 0.5))
      return s, s

    _, states = jax.lax.scan(body, s0, length=3)
    return s0, states

  key = jax.random.PRNGKey(3)
  # Less LLVM optimisation: this program runs once, and compiling it is most of the test's time.
  fast = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}
  s0, states = jax.jit(run).lower(key).compile(fast)(key)
  return brax_env, s0, states


def test_adapter_shapes(rollout):
  brax_env, s0, states = rollout
  assert brax_env.observation_size == 60 + 8 + 3  # rays, ball proprioception, pos, heading
  assert brax_env.action_size == 2 and brax_env.backend == "mjx"
  assert s0.obs.shape == (4, brax_env.observation_size) and s0.obs.dtype == jnp.float32
  assert states.obs.shape == (3, 4, brax_env.observation_size)
  for x in (states.reward, states.done, states.info["truncation"], states.info["episode_done"]):
    assert x.shape == (3, 4) and x.dtype == jnp.float32
  assert np.all(np.isfinite(states.obs))


def test_adapter_auto_reset_draws_new_layouts(rollout):
  _, s0, states = rollout
  np.testing.assert_array_equal(states.done[:, 0], [0.0, 1.0, 0.0])  # time limit of 2 steps
  np.testing.assert_array_equal(states.info["truncation"][1], np.ones(4))
  layouts = np.asarray(states.pipeline_state.info.layout)
  np.testing.assert_array_equal(layouts[0], s0.pipeline_state.info.layout)  # same episode
  assert np.any(layouts[1] != layouts[0])  # the episode ended: new layouts drawn
  # The new episode starts at the start pose, not where the old one ended.
  x = np.asarray(states.pipeline_state.obs.pos[:, :, 0])
  assert np.all(np.abs(x[1]) < 0.2)


def test_compile_ahead_compiles_the_epoch_once_and_only_it():
  real_pmap = jax.pmap

  def training_epoch(x):
    return x * 2

  def other(x):
    return x + 1

  x = device_put_replicated(jnp.arange(3.0), jax.local_devices()[:1])
  with compile_ahead() as made:
    epoch, plain = jax.pmap(training_epoch, axis_name=BRAX_PMAP_AXIS), jax.pmap(other)
    y = epoch(epoch(x))
  assert jax.pmap is real_pmap and len(made) == 1 and made[0] is epoch and plain is not epoch
  np.testing.assert_array_equal(y, [[0.0, 4.0, 8.0]])
  assert epoch.compile_s > 0 and not epoch.recompiled and epoch.memory is not None
  epoch(x.astype(jnp.int32))  # new argument types: compiled once more, and said so
  assert epoch.recompiled


class _Drift(BraxEnv):
  """A batched 3-d linear system, reward -|obs|^2, episodes that never end: compiles fast."""

  def _state(self, obs, reward):
    zeros = jnp.zeros(obs.shape[:1])
    return BraxState(pipeline_state=None, obs=obs, reward=reward, done=zeros, metrics={},
                     info={"truncation": zeros, "episode_done": zeros, "episode_metrics": {}})

  def reset(self, rng):
    return self._state(jax.vmap(lambda k: jax.random.normal(k, (3,)))(rng),
                       jnp.zeros(rng.shape[:1]))

  def step(self, state, action):
    obs = 0.9 * state.obs + 0.1 * jnp.pad(action, ((0, 0), (0, 1)))
    return self._state(obs, -jnp.sum(obs ** 2, axis=-1))

  observation_size = property(lambda self: 3)
  action_size = property(lambda self: 2)
  backend = property(lambda self: "none")


def test_run_brax_ppo_times_brax_train_epochs(tmp_path):
  """Brax's real ppo.train, through the shim, on a tiny env: 2 warm-up + 3 timed epochs."""
  kw = dict(num_envs=8, unroll_length=4, num_minibatches=2, batch_size=4, num_updates_per_batch=2,
            episode_length=10,
            network_factory=functools.partial(ppo_networks.make_ppo_networks,
                                              policy_hidden_layer_sizes=(8,),
                                              value_hidden_layer_sizes=(8,)))
  assert env_steps_per_update(kw) == 32
  had, real_pmap = hasattr(jax, "device_put_replicated"), jax.pmap
  lock = str(tmp_path / "timing.lock")
  run = run_brax_ppo(_Drift(), kw, timed_epochs=3, updates_per_epoch=2, lock_path=lock)
  with open(lock, "a") as f:  # the lock is free again once train() has returned
    fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
  assert hasattr(jax, "device_put_replicated") == had and jax.pmap is real_pmap
  assert len(run.epoch_s) == WARMUP_EPOCHS + 3 and run.timed_s == run.epoch_s[WARMUP_EPOCHS:]
  assert len(run.wall_between_s) == 3 and run.env_steps_per_epoch == 2 * 32
  # The first epoch holds the compile, timed alone inside it; later epochs do not recompile.
  assert 0 < run.compile_s < run.epoch_s[0] and not run.recompiled
  assert max(run.timed_s) < run.compile_s and run.total_s > sum(run.epoch_s)
  assert run.memory is not None and run.memory.total > 0
  assert run.timing.median_s == pytest.approx(float(np.median(run.timed_s)))
  # Flat MLPs 3 -> 8 -> (2 means + 2 scales), 3 -> 8 -> 1.
  assert (run.policy_params, run.value_params) == (3 * 8 + 8 + 8 * 4 + 4, 3 * 8 + 8 + 8 + 1)
