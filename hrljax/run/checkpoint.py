"""Atomic orbax checkpoints of what training learns: both levels' parameters, normalisers and
optimiser states, the training key and the update counter.

The envs' in-flight episodes are not saved: the training loop restarts them right after each
checkpoint (from the saved key), so a resumed run continues exactly as the uninterrupted one.

A checkpoint holds a whole population: every leaf has a leading member axis (P, ...) but the
shared update counter. Checkpoints of the single-seed runs written before populations existed
have no member axis; `restore` reads them as a population of one.

Each checkpoint folder also holds `DIGEST_FILE`, the SHA-256 of every other file in it, written
once orbax has committed the folder: `restore` refuses a checkpoint whose files differ from it
(truncated, overwritten, missing) before orbax reads any of them, and `restore_newest` falls
back to the newest checkpoint that reads.

In a multi-process run (`hrljax.run.devices`) every process calls `save` alike, with the same
global (replicated) arrays: one orbax manager over all processes writes each array once (from
its first replica, on process 0) and commits the folder, process 0 alone then writes its
digest, and a barrier holds every process until it is there.
Everything else (`latest_update`, `updates`, `restore`, `leaves`) any process calls by itself,
through a manager of its own process alone, reading what the shared file system holds.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from flax import struct

from hrljax.hrl import ppo
from hrljax.run import devices

KEEP = 3
"""Checkpoints kept per run (older ones are deleted once a newer one is complete)."""

DIGEST_FILE = "digest.json"
"""In each checkpoint folder: {relative path: SHA-256} of every other file in it."""


class Unreadable(Exception):
  """A checkpoint (or every checkpoint of a folder) cannot be read; the message names it."""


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


def like(init_levels: Callable[[jax.Array], tuple], size: int = 1) -> Checkpoint:
  """The structure of a checkpoint of a population of `size` members whose level states
  `init_levels(key) -> (hl, ll)` makes (`Trainer.init_levels`, or
  `hrljax.hrl.trainer.fresh_levels` without a trainer): shapes and dtypes only, computed
  without running anything; what `restore` needs."""
  keys = jax.ShapeDtypeStruct((size, 2), jnp.uint32)
  hl, ll = jax.eval_shape(jax.vmap(init_levels), keys)
  return Checkpoint(hl=hl, ll=ll, rng=keys, update=jax.ShapeDtypeStruct((), jnp.int32))


@contextlib.contextmanager
def _manager(directory: str, every_process: bool = False) -> Iterator[ocp.CheckpointManager]:
  """An orbax manager of `directory` (`_orbax_manager`), its log lines held back (it logs an
  error line for every damaged checkpoint it lists; `restore` reports those itself, in one
  line)."""
  absl = logging.getLogger("absl")
  level = absl.level
  absl.setLevel(logging.CRITICAL)
  try:
    with _orbax_manager(directory, every_process) as m:
      yield m
  finally:
    absl.setLevel(level)


def _orbax_manager(directory: str, every_process: bool) -> ocp.CheckpointManager:
  """A manager over every process (`every_process`: each must make the same calls, which
  wait on each other), or, in a multi-process run, over this process alone (no barriers)."""
  alone = {}
  if jax.process_count() > 1 and not every_process:
    me = jax.process_index()
    alone = {"multiprocessing_options": ocp.options.MultiprocessingOptions(
        primary_host=me, active_processes={me})}
  return ocp.CheckpointManager(
      os.path.abspath(directory), item_handlers=ocp.StandardCheckpointHandler(),
      options=ocp.CheckpointManagerOptions(max_to_keep=KEEP, create=True,
                                           enable_async_checkpointing=False, **alone))


def latest_update(directory: str) -> int | None:
  """The update number of the newest complete checkpoint in `directory`, or None."""
  if not os.path.isdir(directory):
    return None
  with _manager(directory) as m:
    return m.latest_step()


def updates(directory: str) -> list[int]:
  """The update numbers of every complete checkpoint in `directory`, newest first."""
  if not os.path.isdir(directory):
    return []
  with _manager(directory) as m:
    return sorted(m.all_steps(), reverse=True)


def save(directory: str, ckpt: Checkpoint) -> None:
  """Saves `ckpt` under its update number, then its digest; orbax writes to a temporary folder
  and renames it when complete, so a crash never leaves a half-written checkpoint as the
  latest (one killed before its digest is written is read without the check).

  Arrays placed on several devices of one process (`hrljax.run.devices`: replicated) are saved
  as host copies. In a multi-process run every process calls `save` with the same global
  (replicated) `ckpt`, saved as it is: orbax there refuses arrays local to one process, which
  host copies of brax's normaliser counts turn back into (`UInt64` casts its fields with
  `jnp.uint32`); orbax writes each array from its first replica, process 0 writes the digest,
  and every process returns once it is written. Either reads on any topology (`restore`,
  `leaves`)."""
  step = int(ckpt.update)
  if jax.process_count() == 1 and any(len(x.sharding.device_set) > 1 for x in
                                      jax.tree.leaves(ckpt) if isinstance(x, jax.Array)):
    ckpt = jax.device_get(ckpt)
  devices.sync(f"hrljax: checkpoint {step}")  # orbax's own barriers are gloo's (30 s)
  with _manager(directory, every_process=True) as m:
    m.save(step, args=ocp.args.StandardSave(ckpt), force=True)
    m.wait_until_finished()
  try:
    if devices.is_primary():
      folder = os.path.join(directory, str(step))
      tmp = os.path.join(folder, DIGEST_FILE + ".tmp")
      with open(tmp, "w") as f:
        json.dump(_digest(folder), f, indent=0)
      os.replace(tmp, os.path.join(folder, DIGEST_FILE))
  finally:
    devices.sync(f"hrljax: checkpoint {step} digest")


def _digest(folder: str) -> dict[str, str]:
  """{path relative to `folder`: SHA-256} of every file under it but the digest's own."""
  out = {}
  for root, _, names in os.walk(folder):
    for name in names:
      path = os.path.join(root, name)
      rel = os.path.relpath(path, folder)
      if not rel.startswith(DIGEST_FILE):
        with open(path, "rb") as f:
          out[rel] = hashlib.sha256(f.read()).hexdigest()
  return dict(sorted(out.items()))


def _check_digest(folder: str) -> None:
  """Raises Unreadable, naming a file, when `folder`'s files differ from its digest (no
  digest: nothing to check, as for checkpoints written before digests)."""
  path = os.path.join(folder, DIGEST_FILE)
  if not os.path.isfile(path):
    return
  try:
    with open(path) as f:
      expected = json.load(f)
  except (OSError, ValueError) as e:
    raise Unreadable(f"{folder}: its {DIGEST_FILE} is unreadable ({e})") from e
  found = _digest(folder)
  bad = sorted(n for n in set(expected) | set(found) if expected.get(n) != found.get(n))
  if bad:
    what = ("missing" if bad[0] not in found else "not in its digest" if bad[0] not in expected
            else "damaged")
    more = f" (and {len(bad) - 1} more files)" if len(bad) > 1 else ""
    raise Unreadable(f"{folder}: {bad[0]} is {what}{more}")


def _first_line(e: Exception) -> str:
  return (str(e).strip().splitlines() or [type(e).__name__])[0][:200]


def restore(directory: str, like: Checkpoint, update: int | None = None) -> Checkpoint:
  """Restores the checkpoint of `update` (default: the newest) into the structure of `like`
  (a `Checkpoint` of arrays or `jax.ShapeDtypeStruct`s), onto this process's first device,
  whatever devices saved it (a run trained on a GPU loads on a CPU-only machine, one trained
  on several devices or hosts on one device, and back).

  A checkpoint without a member axis (a single-seed run from before populations) is read as
  the population of one, if `like` has one member.

  Raises:
    FileNotFoundError: when `directory` holds no checkpoint.
    Unreadable: when the checkpoint's files differ from its digest or orbax cannot read it.
    ValueError: when the checkpoint holds another number of members than `like`.
  """
  with _manager(directory) as m:
    step, folder = _checked_step(m, directory, update)
    try:
      saved_rng = tuple(m.item_metadata(step)["rng"].shape)
    except Exception as e:  # orbax's errors for a damaged folder are of many types
      raise Unreadable(f"{folder}: {_first_line(e)}") from e
    size = like.rng.shape[0]
    legacy = saved_rng == like.rng.shape[1:]
    if not legacy and saved_rng[:1] != (size,):
      raise ValueError(f"{directory} step {step} holds a population of {saved_rng[0]}, not "
                       f"{size}")
    if legacy and size != 1:
      raise ValueError(f"{directory} step {step} holds a single-seed run, not a population of "
                       f"{size}")
    here = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    target = _one_member(like) if legacy else like
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=here),
                            target)
    try:
      restored = m.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as e:  # as above
      raise Unreadable(f"{folder}: {_first_line(e)}") from e
  if legacy:
    grow = lambda x: x[None]
    restored = restored.replace(hl=jax.tree.map(grow, restored.hl),
                                ll=jax.tree.map(grow, restored.ll), rng=grow(restored.rng))
  return restored


def _checked_step(m, directory: str, update: int | None) -> tuple[int, str]:
  """Checkpoint `update` of manager `m` (default: the newest) and its folder, whose files were
  checked against its digest.

  Raises:
    FileNotFoundError: when `directory` holds no checkpoint.
    Unreadable: when the folder's files differ from its digest.
  """
  step = m.latest_step() if update is None else update
  if step is None:
    raise FileNotFoundError(f"no checkpoint in {directory}")
  folder = os.path.join(directory, str(step))
  _check_digest(folder)
  return step, folder


def _one_member(like: Checkpoint) -> Checkpoint:
  """`like` without its member axis (the layout of a pre-population checkpoint)."""
  drop = lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype)
  return like.replace(hl=jax.tree.map(drop, like.hl), ll=jax.tree.map(drop, like.ll),
                      rng=drop(like.rng))


def leaves(directory: str, update: int | None = None) -> dict[str, np.ndarray]:
  """Every leaf of checkpoint `update` (default: the newest) by its path in the saved tree
  (e.g. "['ll']['params']['nets']..."), read without knowing the trainer's structure, to
  compare runs; its digest is checked as `restore` checks it.

  Raises:
    FileNotFoundError: when `directory` holds no checkpoint.
    Unreadable: as `restore`.
  """
  here = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
  with _manager(directory) as m:
    step, folder = _checked_step(m, directory, update)
    try:  # onto this process's first device (a multi-process save's arrays name its devices)
      saved = m.item_metadata(step).tree
      abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=here),
                              saved)
      tree = m.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as e:  # as in `restore`
      raise Unreadable(f"{folder}: {_first_line(e)}") from e
  return {jax.tree_util.keystr(path): np.asarray(x)
          for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]}


def restore_newest(directory: str,
                   like: Checkpoint) -> tuple[Checkpoint, list[tuple[int, str]]]:
  """The newest checkpoint of `directory` that reads (`restore`), and (update, why, in one line
  naming its folder) of each newer one, which did not.

  Raises:
    FileNotFoundError: when `directory` holds no checkpoint.
    Unreadable: when none reads, naming `directory` and the newest's fault.
    ValueError: when the checkpoints hold another number of members than `like`.
  """
  found = updates(directory)
  if not found:
    raise FileNotFoundError(f"no checkpoint in {directory}")
  skipped = []
  for step in found:
    try:
      return restore(directory, like, step), skipped
    except Unreadable as e:
      skipped.append((step, str(e)))
  raise Unreadable(f"no readable checkpoint in {directory} ({len(found)} tried; the newest, "
                   f"{skipped[0][1]})")


def set_aside(directory: str, step: int) -> str:
  """Moves checkpoint `step` out of `directory` into `<directory>-unreadable/` (keeping it for
  a post-mortem, out of the way of the checkpoint that will be written under its number);
  returns where it went."""
  aside = directory.rstrip(os.sep) + "-unreadable"
  os.makedirs(aside, exist_ok=True)
  target, n = os.path.join(aside, str(step)), 1
  while os.path.exists(target):
    target, n = os.path.join(aside, f"{step}-{n}"), n + 1
  os.replace(os.path.join(directory, str(step)), target)
  return target
