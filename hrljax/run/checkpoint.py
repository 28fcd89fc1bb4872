"""Atomic orbax checkpoints of what training learns: both levels' parameters, normalisers and
optimiser states, the training key and the update counter.

The envs' in-flight episodes are not saved: the training loop restarts them right after each
checkpoint (from the saved key), so a resumed run continues exactly as the uninterrupted one.

A checkpoint holds a whole population: every leaf has a leading member axis (P, ...) but the
shared update counter. Checkpoints of the single-seed runs written before populations existed
have no member axis; `restore` reads them as a population of one.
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


def like(trainer, size: int = 1) -> Checkpoint:
  """The structure of a checkpoint of a population of `size` members of `trainer` (a
  `hrljax.hrl.train.Trainer`): shapes and dtypes only, computed without running anything;
  what `restore` needs."""
  keys = jax.ShapeDtypeStruct((size, 2), jnp.uint32)
  hl, ll = jax.eval_shape(jax.vmap(trainer.init_levels), keys)
  return Checkpoint(hl=hl, ll=ll, rng=keys, update=jax.ShapeDtypeStruct((), jnp.int32))


def _manager(directory: str) -> ocp.CheckpointManager:
  return ocp.CheckpointManager(
      os.path.abspath(directory), item_handlers=ocp.StandardCheckpointHandler(),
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

  A checkpoint without a member axis (a single-seed run from before populations) is read as
  the population of one, if `like` has one member.

  Raises:
    FileNotFoundError: when `directory` holds no checkpoint.
    ValueError: when the checkpoint holds another number of members than `like`.
  """
  with _manager(directory) as m:
    step = m.latest_step() if update is None else update
    if step is None:
      raise FileNotFoundError(f"no checkpoint in {directory}")
    size = like.rng.shape[0]
    saved_rng = tuple(m.item_metadata(step)["rng"].shape)
    legacy = saved_rng == like.rng.shape[1:]
    if not legacy and saved_rng[:1] != (size,):
      raise ValueError(f"{directory} step {step} holds a population of {saved_rng[0]}, not "
                       f"{size}")
    if legacy and size != 1:
      raise ValueError(f"{directory} step {step} holds a single-seed run, not a population of "
                       f"{size}")
    here = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    target = _one_member(like) if legacy else like
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=here),
                            target)
    restored = m.restore(step, args=ocp.args.StandardRestore(abstract))
  if legacy:
    grow = lambda x: x[None]
    restored = restored.replace(hl=jax.tree.map(grow, restored.hl),
                                ll=jax.tree.map(grow, restored.ll), rng=grow(restored.rng))
  return restored


def _one_member(like: Checkpoint) -> Checkpoint:
  """`like` without its member axis (the layout of a pre-population checkpoint)."""
  drop = lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype)
  return like.replace(hl=jax.tree.map(drop, like.hl), ll=jax.tree.map(drop, like.ll),
                      rng=drop(like.rng))
