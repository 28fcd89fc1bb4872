"""Several devices and several hosts for one run: a `jax.sharding.Mesh` over the env batch (or
over the population's members), and `jax.distributed` from the environment.

One device is today's path, untouched: `placement` returns None and nothing here is used. On
several devices the population's jitted functions get explicit shardings (`Placement.jit`):

- the rollout carry (env states and pending HL decisions, `(P, B, ...)`) is split over the mesh
  along the env axis B (`SHARD_ENVS`), or every member-indexed leaf along the member axis P
  (`SHARD_MEMBERS`: each device trains whole members, no communication at all);
- parameters, normalisers, optimiser states, keys and the update counter are replicated (with
  `SHARD_MEMBERS`, split with their members).

Nothing in the traced functions names a device: XLA's partitioner (GSPMD) inserts the
collectives itself. With `SHARD_ENVS` the rollout runs on each device's envs; PPO's flattening
of `[T, k, B]` samples and its random permutation over all of them need every sample, so the
samples are gathered onto every device and each device runs the whole (identical) PPO update,
gradients and normaliser statistics included: no gradient all-reduce is needed, and a device's
parameters stay those of the one-device run up to XLA's reduction order (measured in
tests/run/test_devices.py). The gather costs one all-gather of the rollout's samples per update
and leaves PPO unsplit; see docs/devices.md.

`--devices` is a run-time flag of the entry points, not a `TrainConfig` field: it changes no
result beyond reduction order, so a run may resume on another number of devices (a config
field would be written to config.json and a resume with another value refused), and the
checkpoints hold host-independent, replicated arrays (`checkpoint.restore` reads them onto one
device whatever wrote them).

Several hosts: `initialize` joins the processes named by `COORDINATOR_VAR`, `NUM_PROCESSES_VAR`
and `PROCESS_ID_VAR` (`jax.distributed.initialize`) before anything else touches JAX; the mesh
then spans every process's devices. Every process runs the same loop on the same run directory
(a file system all hosts share): process 0 alone writes it (`is_primary`: config, metrics,
plots, summary, lock, checkpoint digests), every process takes part in each checkpoint's save
(orbax writes each array once) and reads the checkpoints by itself, and all stop at the same
update (`agreed`). docs/devices.md, "Several hosts".
"""

from __future__ import annotations

import dataclasses
import os
import typing
from typing import Any, Callable, Literal, Mapping

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from hrljax.run.errors import UserError

MESH_AXIS = "devices"
"""The one axis of the mesh."""

SHARD_ENVS = "envs"
"""Split every member's env batch over the devices (parameters replicated)."""

SHARD_MEMBERS = "members"
"""Place whole population members on each device (nothing replicated but the counter)."""

Shard = Literal["envs", "members"]

COORDINATOR_VAR = "JAX_COORDINATOR_ADDRESS"
"""host:port of process 0's coordinator service, the same in every process."""

NUM_PROCESSES_VAR = "JAX_NUM_PROCESSES"
"""How many processes (usually one per host) take part."""

PROCESS_ID_VAR = "JAX_PROCESS_ID"
"""This process's index, 0 to JAX_NUM_PROCESSES - 1; 0 writes the run directory."""

DISTRIBUTED_VARS = (COORDINATOR_VAR, NUM_PROCESSES_VAR, PROCESS_ID_VAR)


def _int_var(environ: Mapping[str, str], name: str) -> int:
  try:
    return int(environ[name])
  except ValueError:
    raise UserError(f"{name} must be an integer, got {environ[name]!r}") from None


def distributed_args(environ: Mapping[str, str]) -> dict[str, Any] | None:
  """The `jax.distributed.initialize` arguments that `environ` names, or None when it names
  none of `DISTRIBUTED_VARS` (a single-process run).

  Raises:
    UserError: when only some of them are set, or the counts are not integers in range.
  """
  given = [v for v in DISTRIBUTED_VARS if environ.get(v)]
  if not given:
    return None
  missing = [v for v in DISTRIBUTED_VARS if v not in given]
  if missing:
    raise UserError(f"a multi-process run needs {', '.join(DISTRIBUTED_VARS)}; "
                    f"{', '.join(missing)} {'is' if len(missing) == 1 else 'are'} not set")
  count, index = _int_var(environ, NUM_PROCESSES_VAR), _int_var(environ, PROCESS_ID_VAR)
  if count < 1 or not 0 <= index < count:
    raise UserError(f"{PROCESS_ID_VAR}={index} must be in 0..{NUM_PROCESSES_VAR}-1 "
                    f"(JAX_NUM_PROCESSES={count})")
  return {"coordinator_address": environ[COORDINATOR_VAR], "num_processes": count,
          "process_id": index}


def initialize(environ: Mapping[str, str] | None = None) -> bool:
  """Joins a multi-process run when the environment names one (`distributed_args`); call it
  before anything else uses JAX. Returns whether it did.

  On CPUs, cross-process collectives go through gloo (JAX's default for CPU).

  Raises:
    UserError: on incomplete or malformed variables (`distributed_args`).
  """
  args = distributed_args(os.environ if environ is None else environ)
  if args is None:
    return False
  jax.distributed.initialize(**args)
  return True


def is_primary() -> bool:
  """Whether this process writes the run directory (config, metrics, plots, summary, lock,
  checkpoint digests): process 0, the only one of a single-process run."""
  return jax.process_index() == 0


SYNC_TIMEOUT_S = 3600
"""How long `sync` waits for the other processes: longer than any compile (a process can
compile for many minutes while the others, their executables from the persistent cache,
wait)."""

_syncs = [0]  # barriers passed: every process passes the same ones in the same order


def sync(name: str) -> None:
  """Waits until every process reaches `sync(name)` (nothing in a single-process run).

  A barrier of the coordination service (orbax's), not a collective over the devices: on CPUs
  gloo gives up on a peer after 30 s, which one process's compile or file writes can exceed
  (`jax.experimental.multihost_utils.sync_global_devices` is such a collective)."""
  if jax.process_count() == 1:
    return
  import orbax.checkpoint as ocp
  _syncs[0] += 1
  wait = ocp.multihost.get_barrier_sync_fn(processes=set(range(jax.process_count())))
  wait(key=f"{name} #{_syncs[0]}", timeout_ms=SYNC_TIMEOUT_S * 1000)


def primary_first(primary: Callable[[], Any], follower: Callable[[], Any]) -> Any:
  """Runs `primary()` in process 0, then, once it is done (or failed), `follower()` in every
  other process; returns what this process's call returned. A single-process run calls
  `primary()` alone."""
  if jax.process_count() == 1:
    return primary()
  if is_primary():
    try:
      return primary()
    finally:
      sync("hrljax: primary first")
  sync("hrljax: primary first")
  return follower()


STOP_SIGNALS = (None, "SIGTERM", "SIGINT")
"""What `agreed` sends of the signal that asked to stop."""


def agreed(out_of_time: bool, stop_by: str | None) -> tuple[bool, str | None]:
  """`out_of_time` and `stop_by` agreed by every process (as they are in a single-process run):
  out of time when any process's clock says so, stopped by the signal of the first process
  (by index) that one reached, so that all processes of a run stop at the same update."""
  if jax.process_count() == 1:
    return out_of_time, stop_by
  from jax.experimental import multihost_utils
  mine = np.array([int(out_of_time), STOP_SIGNALS.index(stop_by)], np.int32)
  every = np.asarray(multihost_utils.process_allgather(mine)).reshape(-1, 2)
  signals = [STOP_SIGNALS[int(i)] for i in every[:, 1] if i]
  return bool(every[:, 0].any()), (signals[0] if signals else None)


def check_count(devices: int | None) -> int:
  """The number of devices per process a run uses: `devices`, default every local one.

  Raises:
    UserError: when `devices` is below 1 or above the local device count.
  """
  local = jax.local_device_count()
  if devices is None:
    return local
  if not 1 <= devices <= local:
    raise UserError(f"--devices {devices}: this process has {local} "
                    f"{jax.default_backend().upper()} device{'s' * (local != 1)} (1 to {local})")
  return devices


def mesh_devices(devices: int | None) -> list[jax.Device]:
  """The first `devices` local devices of every process (`check_count`), process by process."""
  per_process = check_count(devices)
  out = []
  for p in range(jax.process_count()):
    out += [d for d in jax.devices() if d.process_index == p][:per_process]
  return out


@dataclasses.dataclass(frozen=True)
class Placement:
  """Where a population's state lives on a mesh of several devices.

  Attributes:
    mesh: a 1-D mesh over the devices (axis `MESH_AXIS`).
    shard: what the devices split: `SHARD_ENVS` or `SHARD_MEMBERS`.
  """

  mesh: Mesh
  shard: Shard = SHARD_ENVS

  @property
  def count(self) -> int:
    """Devices in the mesh (over every process)."""
    return self.mesh.size

  @property
  def replicated(self) -> NamedSharding:
    """Every device holds the whole array."""
    return NamedSharding(self.mesh, PartitionSpec())

  def _split(self, axis: int) -> NamedSharding:
    return NamedSharding(self.mesh, PartitionSpec(*([None] * axis), MESH_AXIS))

  def replicate(self, tree: Any) -> Any:
    """`replicated` for every leaf of `tree`."""
    return jax.tree.map(lambda _: self.replicated, tree)

  def state(self, state: Any) -> Any:
    """The shardings of a population `TrainState` (arrays or shapes): a `TrainState` of
    `NamedSharding`s, the carry's env states and decisions split along their env axis 1 (or
    every member-indexed leaf along axis 0), the rest replicated."""
    if self.shard == SHARD_MEMBERS:
      by_member = lambda tree: jax.tree.map(lambda _: self._split(0), tree)
      return state.replace(hl=by_member(state.hl), ll=by_member(state.ll),
                           carry=by_member(state.carry), rng=by_member(state.rng),
                           update=self.replicated)
    carry = None if state.carry is None else state.carry.replace(
        env=jax.tree.map(lambda _: self._split(1), state.carry.env),
        decision=jax.tree.map(lambda _: self._split(1), state.carry.decision),
        rng=self.replicated)
    return state.replace(hl=self.replicate(state.hl), ll=self.replicate(state.ll), carry=carry,
                         rng=self.replicated, update=self.replicated)

  def members(self, tree: Any) -> Any:
    """Shardings of a tree of member-indexed leaves (parameters, keys, metrics, `(P, ...)`):
    replicated, or split by member with `SHARD_MEMBERS`."""
    one = self._split(0) if self.shard == SHARD_MEMBERS else self.replicated
    return jax.tree.map(lambda _: one, tree)

  def put(self, tree: Any, shardings: Any) -> Any:
    """`tree` placed on `shardings` (no copy where a leaf already lies there). Every other leaf
    must be whole in this process (a host value, or an array on this process's devices): each
    process places its own shards from its copy (`jax.make_array_from_callback`, which, unlike
    `jax.device_put` of a host value, does not compare the copies across processes, a check the
    NaN returns of staggered episodes would fail)."""
    def place(x, s):
      if isinstance(x, jax.Array) and x.sharding == s:
        return x
      host = np.asarray(x)
      return jax.make_array_from_callback(host.shape, s, lambda index: host[index])
    return jax.tree.map(place, tree, shardings)


def check_divides(num_envs: int, population_size: int, placement: Placement) -> None:
  """Refuses a batch that does not split evenly over the mesh.

  Raises:
    UserError: in one line, naming the flag and the device count.
  """
  n = placement.count
  if placement.shard == SHARD_MEMBERS and population_size % n:
    raise UserError(f"a population of {population_size} members does not split over {n} "
                    f"devices: give a multiple of {n} seeds, or --devices that divides "
                    f"{population_size}, or --shard envs")
  if placement.shard == SHARD_ENVS and num_envs % n:
    raise UserError(f"--num-envs {num_envs} does not split over {n} devices: give a multiple "
                    f"of {n}, or --devices that divides {num_envs}")


def placement(devices: int | None, num_envs: int, population_size: int,
              shard: Shard = SHARD_ENVS) -> Placement | None:
  """The placement of a run on `devices` devices per process (default: every local one), or
  None on one device in all (today's path: no shardings anywhere).

  Raises:
    UserError: on a device count out of range (`check_count`) or a batch that does not split
      over the mesh (`check_divides`).
  """
  if shard not in typing.get_args(Shard):
    raise UserError(f"--shard must be {' or '.join(typing.get_args(Shard))}, got {shard!r}")
  chosen = mesh_devices(devices)
  if len(chosen) == 1:
    return None
  where = Placement(mesh=Mesh(np.array(chosen), (MESH_AXIS,)), shard=shard)
  check_divides(num_envs, population_size, where)
  return where


@dataclasses.dataclass(frozen=True)
class Jitted:
  """A population's functions jitted for a placement, each taking and returning placed state.

  Attributes:
    init: `(keys, hl, ll) -> state`.
    restart: `state -> state` (any placement in: it is placed first).
    update: `state -> (state, metrics)`, the state donated.
    evaluate: `(hl, ll, keys) -> EvalMetrics`.
  """

  init: Callable[..., Any]
  restart: Callable[[Any], Any]
  update: Callable[[Any], Any]
  evaluate: Callable[..., Any]


def _compiled_together(fn: Callable[..., Any], name: str) -> Callable[..., Any]:
  """`fn` (jitted), whose first call in a multi-process run compiles it (`lower`, `compile`,
  which the call then reuses) and waits for every process to have compiled it before running
  it: on CPUs a process whose executable came from the persistent compilation cache would
  otherwise wait in the first collective, and gloo gives up after 30 s. (On CPUs the cache
  serves process 0 alone: JAX writes entries from process 0 only, and the CPU topology's
  fingerprint in the key differs by process.) A single-process run gets `fn` itself."""
  if jax.process_count() == 1:
    return fn
  compiled = []

  def call(*args):
    if not compiled:
      fn.lower(*args).compile()
      sync(f"hrljax: compiled {name}")
      compiled.append(name)
    return fn(*args)

  return call


def jit(pop, where: Placement) -> Jitted:
  """`pop`'s (a `Population`) init, restart, update and evaluation jitted with the shardings of
  `where`: states come out placed (`Placement.state`), metrics and evaluations replicated (a
  few scalars per member, which every process can then read). Only `init` is traced here, for
  the state's shape: the outputs' replicated sharding is one prefix for their whole tree, so
  that update and evaluation are traced once, when they are first lowered (tracing each for
  its output's shape as well made a resumed 4-device CPU run take 99 s instead of 67 s)."""
  keys = jax.ShapeDtypeStruct((pop.size, 2), np.uint32)
  shape = jax.eval_shape(pop.init, keys)
  state = where.state(shape)
  init = jax.jit(pop.init)
  restart = _compiled_together(jax.jit(pop.restart, out_shardings=state), "restart")
  update = _compiled_together(jax.jit(pop.update, in_shardings=(state,),
                                      out_shardings=(state, where.replicated), donate_argnums=0),
                              "update")
  evaluate = _compiled_together(jax.jit(pop.evaluate_params, out_shardings=where.replicated),
                                "evaluate")

  def placed_init(keys, hl=None, ll=None):
    return where.put(init(keys, hl, ll), state)

  def placed_restart(s):
    return restart(where.put(s, where.state(s)))

  def placed_evaluate(hl, ll, keys):
    put = lambda tree: None if tree is None else where.put(tree, where.members(tree))
    return evaluate(put(hl), put(ll), put(keys))

  return Jitted(init=placed_init, restart=placed_restart, update=update,
                evaluate=placed_evaluate)
