"""The Brax adapter on our env, and the jax `device_put_replicated` shim Brax's PPO needs."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from brax.training.agents.ppo import train as brax_ppo

from hrljax.bench.brax_peer import (BRAX_PMAP_AXIS, BraxCorridor, brax_kwargs,
                                    device_put_replicated_shim)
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

  s0, states = jax.jit(run)(jax.random.PRNGKey(3))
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
