"""The physics of one control step: `n` calls of `mjx.step`, with the sensors read in the last.

Sensors never feed back into the dynamics, and each `mjx.step` rewrites every entry of
`sensordata` from the state it steps, so readings taken in the first `n - 1` substeps are
thrown away. Those substeps run on a copy of the model with sensors disabled
(`mjDSBL_SENSOR`, a static flag in MJX): for the Ant, whose accelerometer runs a full
`rne_postconstraint` at every sensor pass, skipping 4 of the 5 passes made its physics about
20% faster on a CPU (README, Speed). The state after the `n` substeps, `sensordata` included,
is that of `n` plain `mjx.step`s (tested in `tests/envs/test_substeps.py`).

`impl` picks MJX's implementation: 'jax' (MJX in JAX) or 'warp' (MuJoCo Warp, through MJX's
FFI; on a CPU device it runs its kernels on the CPU). Warp keeps one contact pool for all the
worlds that one `jax.vmap` steps together (`DATA_NON_VMAP`: the vmap leaves it unbatched), so
its data is made for `batch_size` envs (`make_data`) and more envs than that lose contacts.
"""

from __future__ import annotations

import copy

import jax
import mujoco
from mujoco import mjx

from hrljax.envs.config import Physics

WARP_CONTACTS_PER_ENV = 48
"""Contacts each env may hold in Warp's shared pool: MuJoCo Warp's own default per world
(`nconmax`) for our walkers; the Ant touches with at most 13 candidate pairs."""


def without_sensors(m: mujoco.MjModel) -> mujoco.MjModel:
  """A copy of `m` whose sensors are disabled; `m` itself is left as it is."""
  quiet = copy.deepcopy(m)
  quiet.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
  return quiet


class Substeps:
  """`n` physics steps of one control step, sensors computed in the last one only.

  Attributes:
    model: the `mjx.Model` of `m`, sensors on (the last substep; everything else reads it).
    quiet: the `mjx.Model` of the first `n - 1` substeps: `m` with sensors disabled (`model`
      itself when `m` has no sensors).
    n: physics steps per call.
    impl: MJX's implementation, 'jax' or 'warp'.
    batch_size: (Warp) how many envs one vmap steps together: sizes the contact pool.
  """

  def __init__(self, m: mujoco.MjModel, n: int, impl: Physics = "jax",
               batch_size: int = 1):
    if n < 1:
      raise ValueError(f"a control step needs at least one physics step, got n={n}")
    if batch_size < 1:
      raise ValueError(f"batch_size must be at least 1, got {batch_size}")
    # This process's first device: MJX's default, jax.devices()[0], belongs to process 0 in a
    # multi-process run (hrljax.run.devices); in a single-process run they are the same.
    self._device = jax.local_devices()[0]
    self._mj_model, self.impl, self.batch_size = m, impl, batch_size
    self.model = self._put(m)
    self.quiet = self._put(without_sensors(m)) if m.nsensor else self.model
    self.n = n

  def _put(self, m: mujoco.MjModel) -> mjx.Model:
    """`m` on the device in this `impl`; Warp's warnings that the solver or its line search used
    all their iterations are turned off (ours run 1 Newton and 4 line-search iterations by
    design; on a GPU the Ant printed the line-search one 14,559 times in one bench process)."""
    model = mjx.put_model(m, impl=self.impl, device=self._device)
    if self.impl == "warp":
      from mujoco.mjx.third_party.mujoco_warp import OverflowType  # pylint: disable=g-import-not-at-top
      quiet = OverflowType.ITERATIONS | OverflowType.LS_ITERATIONS
      flags = model.opt._impl.warn_overflow & ~quiet  # pylint: disable=protected-access
      model = model.tree_replace({"opt._impl.warn_overflow": int(flags)})
    return model

  def make_data(self) -> mjx.Data:
    """Fresh `mjx.Data` of one env for `model` (Warp's with a contact pool for `batch_size`
    envs, which a vmap shares among them)."""
    if self.impl == "warp":
      return mjx.make_data(self._mj_model, impl="warp", device=self._device,
                           naconmax=self.batch_size * WARP_CONTACTS_PER_ENV)
    return mjx.make_data(self.model, device=self._device)

  def __call__(self, d: mjx.Data) -> mjx.Data:
    """Steps one env's `d` `n` times with its controls held (n = 1: no loop is traced, so that
    XLA compiles one `mjx.step`, not two)."""
    if self.n > 1:
      d = jax.lax.fori_loop(0, self.n - 1, lambda _, d: mjx.step(self.quiet, d), d)
    return mjx.step(self.model, d)
