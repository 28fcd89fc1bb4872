"""Atomic orbax checkpoints of what training learns: both levels' parameters, normalisers and
optimiser states, the training key and the update counter.

The envs' in-flight episodes are not saved: the training loop restarts them right after each
checkpoint (from the saved key), so a resumed run continues exactly as the uninterrupted one.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp
from flax import struct

from hrljax.hrl import ppo

KEEP = 3
"""Checkpoints kept per run (older ones are deleted once a newer one is complete)."""


@struct.dataclass
class Checkpoint:
  """The saved part of a `TrainState`.

  Attributes:
    hl: the HL's level state (None for flat agents).
    ll: the LL's (or flat policy's) level state.
    rng: the training key.
    update: () int32 updates done.
  """

  hl: ppo.LevelState | None
  ll: ppo.LevelState
  rng: jax.Array
  update: jax.Array


def like(trainer) -> Checkpoint:
  """The structure of a checkpoint of `trainer` (a `hrljax.hrl.train.Trainer`): shapes and
  dtypes only, computed without running anything; what `restore` needs."""
  hl, ll = jax.eval_shape(trainer.init_levels, jax.random.PRNGKey(0))
  return Checkpoint(hl=hl, ll=ll, rng=jax.eval_shape(jax.random.PRNGKey, 0),
                    update=jax.ShapeDtypeStruct((), jnp.int32))


def _manager(directory: str) -> ocp.CheckpointManager:
  return ocp.CheckpointManager(
      os.path.abspath(directory),
      options=ocp.CheckpointManagerOptions(max_to_keep=KEEP, create=True,
                                           enable_async_checkpointing=False))


def latest_update(directory: str) -> int | None:
  """The update number of the newest complete checkpoint in `directory`, or None."""
  if not os.path.isdir(directory):
    return None
  with _manager(directory) as m:
    return m.latest_step()


def save(directory: str, ckpt: Checkpoint) -> None:
  """Saves `ckpt` under its update number; orbax writes to a temporary folder and renames it
  when complete, so a crash never leaves a half-written checkpoint as the latest."""
  with _manager(directory) as m:
    m.save(int(ckpt.update), args=ocp.args.StandardSave(ckpt), force=True)
    m.wait_until_finished()


def restore(directory: str, like: Checkpoint, update: int | None = None) -> Checkpoint:
  """Restores the checkpoint of `update` (default: the newest) into the structure of `like`
  (a `Checkpoint` of arrays or `jax.ShapeDtypeStruct`s), onto this process's first device,
  whatever devices saved it (a run trained on a GPU loads on a CPU-only machine).

  Raises:
    FileNotFoundError: when `directory` holds no checkpoint.
  """
  with _manager(directory) as m:
    step = m.latest_step() if update is None else update
    if step is None:
      raise FileNotFoundError(f"no checkpoint in {directory}")
    here = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=here),
                            like)
    return m.restore(step, args=ocp.args.StandardRestore(abstract))
