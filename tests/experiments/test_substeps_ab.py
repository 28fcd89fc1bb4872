"""experiments.substeps_ab: its three ways of looping the physics steps compute one result."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from experiments import substeps_ab
from hrljax.envs import make_config, make_env
from hrljax.envs.substeps import Substeps


def test_variants_step_the_same_physics():
  """From a ball start on the floor (in contact) with a nonzero action, the unrolled and the
  plain loop give every `mjx.Data` field bitwise as `Substeps` does (2 physics steps a call,
  not the env's 5, to keep the unrolled variant's compile short)."""
  env = make_env("ball", config=make_config("short"))
  data = env.reset(jax.random.PRNGKey(3)).data.replace(ctrl=jnp.array([0.7, -0.4]))
  sub = Substeps(env.mj_model, 2)

  def all_three(d):
    return tuple(substeps_ab.VARIANTS[v](sub)(d) for v in ("substeps", "unrolled", "plain"))

  ref, unrolled, plain = jax.jit(all_three)(data)
  assert np.abs(np.asarray(ref.qvel)).max() > 0.0
  for other in (unrolled, plain):
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(ref), jax.tree.leaves(other)):
      np.testing.assert_array_equal(np.asarray(a), np.asarray(b),
                                    err_msg=jax.tree_util.keystr(path))

