"""Traced training functions kept on disk, so that a second run of one config neither traces
nor lowers them, and its compile is a hit in JAX's persistent cache.

JAX's persistent compilation cache (`hrljax.run.cache`) saves only XLA's compile: a process that
finds the training step there still traces and lowers it, 15-30 s on a CPU for the MJX programs
here. A `Function` keeps, per argument signature (the arguments' tree, shapes, dtypes, weak
types and shardings), the function lowered by `jax.export` (StableHLO) in
`DIR/<name>-<digest>.hlo`; every run, the first included, compiles that module (`Exported.call`
under `jax.jit`), so the second run's compile is the first one's, out of the persistent cache.
The digest covers what a trace depends on: the function's name, the config it was built from,
the signature, the source of the `hrljax` package, the versions of JAX, jaxlib, MuJoCo, Flax,
Optax and Brax, the backend and device kind, `XLA_FLAGS` and JAX's numerics flags. A new digest
is a new file; an unreadable file is traced again and replaced.

The module is exported for flat arguments (the leaves), and the output's tree is pickled beside
it: no pytree node of ours needs registering with `jax.export`. The files are pickles: load
only a store you wrote (the default one is under your home).

`prepare([(fn, args), ...])` loads or traces every function in this thread, then compiles them
side by side in threads (XLA compiles without the GIL): a first run pays the longest compile,
not their sum.
"""

from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import os
import pickle
import re
import tempfile
import time
from typing import Any, Callable, Sequence

import jax
from jax import export

from hrljax.run import host

SUFFIX = ".hlo"
PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "brax")
"""Distributions whose version is part of every digest (their code is traced into ours)."""
ANY_CUSTOM_CALL = (export.DisabledSafetyCheck.custom_call("ALL"),)
"""`jax.export` refuses custom calls without a compatibility guarantee across jaxlib versions;
a stored module is only read back by the versions that wrote it (the digest), so all pass."""


@functools.cache
def code_digest() -> str:
  """sha256 of every source file of the `hrljax` package, path and contents."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  h = hashlib.sha256()
  for folder, dirs, files in sorted(os.walk(root)):
    dirs[:] = sorted(d for d in dirs if d != "__pycache__")
    for name in sorted(f for f in files if f.endswith(".py")):
      path = os.path.join(folder, name)
      h.update(os.path.relpath(path, root).encode())
      with open(path, "rb") as f:
        h.update(f.read())
  return h.hexdigest()


@functools.cache
def _environment() -> str:
  """What besides the config and arguments decides a trace and its executable."""
  device = jax.devices()[0]
  flags = ("jax_enable_x64", "jax_default_matmul_precision", "jax_numpy_dtype_promotion")
  installed = host.versions(PACKAGES)
  return repr((code_digest(), [(p, installed.get(p, "-")) for p in PACKAGES], device.platform,
               device.device_kind, jax.device_count(), os.environ.get("XLA_FLAGS", ""),
               [(f, getattr(jax.config, f, None)) for f in flags]))


def _leaf_signature(x: Any) -> tuple:
  if isinstance(x, jax.Array):  # read off the array: `jax.typeof` costs 3x more, every call
    return x.shape, x.dtype, x.weak_type, x.sharding
  aval = jax.typeof(x)
  return aval.shape, aval.dtype, aval.weak_type, None


def signature(leaves: Sequence[Any], tree: Any) -> tuple:
  """The arguments' tree and, per leaf, shape, dtype, weak type and sharding: what decides
  whether one executable takes them (hashable; trees compare by their nodes' equality). Taken
  at every call: about 0.3 ms with the flatten, for a training state of 254 leaves (2-core CPU)."""
  return tree, tuple(_leaf_signature(x) for x in leaves)


def _tree_digest(tree: Any) -> str:
  """A digest of `tree` that is the same in every process: of its pickle once read back (its
  str can hold addresses, MJX's static arrays printing as objects, and a first pickle depends
  on which equal node data happen to be one object)."""
  try:
    return hashlib.sha256(pickle.dumps(pickle.loads(pickle.dumps(tree)))).hexdigest()
  except (pickle.PicklingError, TypeError, AttributeError):
    return re.sub(r" at 0x[0-9a-f]+", "", str(tree))


class Function:
  """`fn` jitted, its lowered modules kept in `directory` (None: traced anew in every process).

  Args:
    fn: the function (not jitted); its arguments and results are pytrees of arrays.
    name: its name in file names and in `events`.
    config: what `fn` was built from (its repr is part of every digest).
    directory: the store, or None.
    donate: whether the executables may reuse the arguments' buffers (`donate_argnums`).

  Attributes:
    events: per executable made ready, (name, 'loaded' | 'traced', seconds).
  """

  def __init__(self, fn: Callable[..., Any], name: str, config: Any, directory: str | None,
               donate: bool = False):
    self.fn, self.name, self.directory, self.donate = fn, name, directory, donate
    self._config = repr(config)
    self._ready: dict[tuple, tuple[Any, Any]] = {}
    self.events: list[tuple[str, str, float]] = []

  def __call__(self, *args):
    leaves, tree = jax.tree.flatten(args)
    sig = signature(leaves, tree)
    ready = self._ready.get(sig)
    if ready is None:
      ready = self._finish(sig, self._start(sig, leaves, tree))
    exe, out_tree = ready
    return out_tree.unflatten(exe(*leaves))

  def path(self, sig: tuple) -> str | None:
    """The file of the module for arguments of signature `sig` (None without a store)."""
    if self.directory is None:
      return None
    tree, leaves = sig
    digest = hashlib.sha256(repr((self.name, self._config, _tree_digest(tree), leaves,
                                  _environment())).encode())
    return os.path.join(self.directory, f"{self.name}-{digest.hexdigest()[:32]}{SUFFIX}")

  def _flat(self, tree: Any) -> tuple[Callable[..., list[Any]], list[Any]]:
    """`fn` on the leaves of arguments of `tree`, returning its output's leaves, and the list
    its output's tree is put in when it is traced."""
    out_tree = []

    def flat(*xs):
      out, t = jax.tree.flatten(self.fn(*tree.unflatten(xs)))
      out_tree.append(t)
      return out

    return flat, out_tree

  def _export(self, leaves: list[Any], tree: Any) -> tuple[export.Exported, Any]:
    """`fn` traced and lowered for flat arguments like `leaves`, and its output's tree."""
    flat, out_tree = self._flat(tree)
    exported = export.export(jax.jit(flat), disabled_checks=ANY_CUSTOM_CALL)(*leaves)
    return exported, out_tree[0]

  @staticmethod
  def _load(path: str | None) -> tuple[export.Exported, Any] | None:
    if path is None or not os.path.exists(path):
      return None
    try:
      with open(path, "rb") as f:
        blob, out_tree = pickle.load(f)
      return export.deserialize(bytearray(blob)), out_tree
    except Exception:  # pylint: disable=broad-except
      return None  # unreadable (truncated, damaged): traced again and replaced

  @staticmethod
  def _store(path: str | None, exported: export.Exported, out_tree: Any) -> None:
    """Writes the module to `path` atomically; a store that cannot be written stays as it is."""
    if path is None:
      return
    try:
      blob = pickle.dumps((bytes(exported.serialize()), out_tree))
      os.makedirs(os.path.dirname(path), exist_ok=True)
      fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
      with os.fdopen(fd, "wb") as f:
        f.write(blob)
      os.replace(tmp, path)
    except (OSError, ImportError, pickle.PicklingError):
      pass  # a read-only store, or no `flatbuffers` to serialize with: traced in every run

  def _start(self, sig: tuple, leaves: list[Any], tree: Any) -> tuple[str, Any, Any, float]:
    """The module loaded or traced (and stored), lowered for compiling: (how, lowered, out
    tree, t0). What `jax.export` refuses (a host callback, say), or a module JAX will not call,
    is lowered in place instead."""
    t0 = time.time()
    path = self.path(sig)
    loaded = self._load(path)
    how = "traced" if loaded is None else "loaded"
    try:
      if loaded is None:
        loaded = self._export(leaves, tree)
        self._store(path, *loaded)
      exported, out_tree = loaded
      lowered = jax.jit(exported.call,
                        donate_argnums=self._donated(leaves)).trace(*leaves).lower()
    except Exception:  # pylint: disable=broad-except
      return ("traced", *self._lowered_in_place(leaves, tree), t0)
    return how, lowered, out_tree, t0

  def _donated(self, leaves: list[Any]) -> tuple[int, ...]:
    return tuple(range(len(leaves))) if self.donate else ()

  def _lowered_in_place(self, leaves: list[Any], tree: Any) -> tuple[Any, Any]:
    """`fn` lowered by `jax.jit` for flat arguments, and its output's tree: not kept, its
    errors raised as `jax.jit` raises them."""
    flat, out_tree = self._flat(tree)
    lowered = jax.jit(flat, donate_argnums=self._donated(leaves)).trace(*leaves).lower()
    return lowered, out_tree[0]

  def _finish(self, sig: tuple, started: tuple[str, Any, Any, float]) -> tuple[Any, Any]:
    how, lowered, out_tree, t0 = started
    self._ready[sig] = lowered.compile(), out_tree
    self.events.append((self.name, how, time.time() - t0))
    return self._ready[sig]


def prepare(calls: Sequence[tuple[Any, tuple]]) -> list[tuple[str, str, float]]:
  """Makes each `(fn, args)`'s executable ready before its first call: its module loaded or
  traced here, then every one compiled side by side in threads. Calls whose `fn` is not a
  `Function` (e.g. a test's wrapper) are left to their first call.

  Returns:
    The (name, 'loaded' | 'traced', seconds) of every executable made ready.
  """
  todo = []
  for fn, args in calls:
    if isinstance(fn, Function):
      leaves, tree = jax.tree.flatten(args)
      sig = signature(leaves, tree)
      if sig not in fn._ready:  # pylint: disable=protected-access
        todo.append((fn, sig, fn._start(sig, leaves, tree)))  # pylint: disable=protected-access
  if not todo:
    return []
  with concurrent.futures.ThreadPoolExecutor(len(todo)) as pool:
    list(pool.map(lambda job: job[0]._finish(job[1], job[2]), todo))  # pylint: disable=protected-access
  return [fn.events[-1] for fn, _, _ in todo]
