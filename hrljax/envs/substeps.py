"""The physics of one control step: `n` calls of `mjx.step`, with the sensors read in the last.

Sensors never feed back into the dynamics, and each `mjx.step` rewrites every entry of
`sensordata` from the state it steps, so readings taken in the first `n - 1` substeps are
thrown away. Those substeps run on a copy of the model with sensors disabled
(`mjDSBL_SENSOR`, a static flag in MJX): for the Ant, whose accelerometer runs a full
`rne_postconstraint` at every sensor pass, skipping 4 of the 5 passes made its physics about
20% faster on a CPU (README, Speed). The state after the `n` substeps, `sensordata` included,
is that of `n` plain `mjx.step`s (tested in `tests/envs/test_substeps.py`).
"""

from __future__ import annotations

import copy

import jax
import mujoco
from mujoco import mjx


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
  """

  def __init__(self, m: mujoco.MjModel, n: int):
    if n < 1:
      raise ValueError(f"a control step needs at least one physics step, got n={n}")
    # This process's first device: MJX's default, jax.devices()[0], belongs to process 0 in a
    # multi-process run (hrljax.run.devices); in a single-process run they are the same.
    here = jax.local_devices()[0]
    self.model = mjx.put_model(m, impl="jax", device=here)
    self.quiet = (mjx.put_model(without_sensors(m), impl="jax", device=here) if m.nsensor
                  else self.model)
    self.n = n

  def __call__(self, d: mjx.Data) -> mjx.Data:
    """Steps one env's `d` `n` times with its controls held."""
    d = jax.lax.fori_loop(0, self.n - 1, lambda _, d: mjx.step(self.quiet, d), d)
    return mjx.step(self.model, d)
