"""Checkpoints restore onto this process's device whatever devices saved them."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.run import checkpoint

SAVE_ON_SECOND_DEVICE = textwrap.dedent("""
    import sys
    import jax, jax.numpy as jnp
    from hrljax.run import checkpoint
    dev = jax.devices()[1]
    put = lambda x: jax.device_put(x, dev)
    checkpoint.save(sys.argv[1], checkpoint.Checkpoint(
        hl=None, ll={"w": put(jnp.arange(6.0).reshape(2, 3))}, rng=put(jax.random.PRNGKey(3)),
        update=put(jnp.int32(7))))
""")


def test_restore_a_checkpoint_saved_on_other_devices(tmp_path):
  """A checkpoint written by a process with two devices, on its second one (as a GPU run's is
  written on a device this machine lacks), restores here with its values, on device 0."""
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
             JAX_PLATFORMS="cpu")
  subprocess.run([sys.executable, "-c", SAVE_ON_SECOND_DEVICE, str(tmp_path)], env=env,
                 check=True, capture_output=True)
  like = checkpoint.Checkpoint(hl=None, ll={"w": jnp.zeros((2, 3))}, rng=jax.random.PRNGKey(0),
                               update=jnp.int32(0))
  got = checkpoint.restore(str(tmp_path), like)
  np.testing.assert_array_equal(got.ll["w"], np.arange(6.0).reshape(2, 3))
  np.testing.assert_array_equal(got.rng, jax.random.PRNGKey(3))
  assert int(got.update) == 7
  assert got.ll["w"].devices() == {jax.devices()[0]}
