"""Shared envs for tests/envs: every body on the short arena, each jitted once.

CPU compilation dominates this suite (a jitted env step compiles in 20-40 s here), so all tests
share, per body, one `jit(vmap(env.reset))` and one `jit(vmap(env.step))` over `N_ENVS` envs and
one random-action rollout of `N_STEPS` steps made with them. The bodies the collected tests use
are built on background threads as soon as the session starts (XLA compiles outside the GIL),
with `COMPILER_OPTIONS` that trade run time for compile time.

The rollout's batch is arranged for the tests that compare envs: envs 0 and 3 start from the
same reset key and receive the same actions, except on `damaged-ball`, whose env 0 receives the
negation of `ball`'s env-0 actions (see `rollout_actions`).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import threading
from typing import Callable, Iterable

import jax
import numpy as np

from hrljax.envs import CorridorEnv, State, make_env

N_ENVS = 4
"""Envs in every compiled batch."""
N_STEPS = 200
"""Env steps (10 s of simulated time) in each body's rollout."""
ROLLOUT_SEED = 0
"""numpy seed of the rollouts' random actions."""
COMPILER_OPTIONS = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
"""XLA:CPU options of the suite's compiles: about 3x faster to compile (an Ant's reset and step
take ~15 s instead of ~55 s of CPU) and about 3x slower to run, a good trade for ~1000 steps
per body. Only code generation changes; results agree to float32 rounding."""


def reset_keys() -> jax.Array:
  """(N_ENVS, 2) reset keys: three distinct keys, then the first one again."""
  keys = jax.random.split(jax.random.PRNGKey(0), N_ENVS - 1)
  return jax.numpy.concatenate([keys, keys[:1]])


def rollout_actions(body: str, action_size: int) -> np.ndarray:
  """(N_STEPS, N_ENVS, action_size) float32 actions uniform in [-1, 1].

  The draw depends only on `action_size`, so `ball` and `damaged-ball` get the same array;
  env 3 repeats env 0's actions, and on `damaged-ball` env 0's actions are negated.
  """
  rng = np.random.default_rng(ROLLOUT_SEED)
  actions = rng.uniform(-1.0, 1.0, (N_STEPS, N_ENVS, action_size)).astype(np.float32)
  actions[:, 3] = actions[:, 0]
  if body == "damaged-ball":
    actions[:, 0] *= -1.0
  return actions


def to_numpy(tree):
  """The pytree with every leaf fetched to a numpy array."""
  return jax.tree.map(np.asarray, jax.device_get(tree))


def stack(trees):
  """Stacks a list of same-structured pytrees along a new leading axis."""
  return jax.tree.map(lambda *xs: np.stack(xs), *trees)


@dataclasses.dataclass(frozen=True)
class Jitted:
  """One body's env on the short arena with its compiled, batched reset and step.

  Attributes:
    env: the env.
    reset: (N_ENVS, 2) keys -> State with a leading (N_ENVS,) axis.
    step: (State, (N_ENVS, action_size) actions) -> State, batched likewise.
  """

  env: CorridorEnv
  reset: Callable[[jax.Array], State]
  step: Callable[[State, jax.Array], State]


@dataclasses.dataclass(frozen=True)
class Rollout:
  """A random-action rollout of one body from `reset_keys()`.

  Attributes:
    env: the env.
    actions: (N_STEPS, N_ENVS, action_size) the actions taken.
    states: numpy State with leading (N_STEPS + 1, N_ENVS) axes; states[0] is the reset
      state and states[t] the state after t steps (auto-reset where done).
  """

  env: CorridorEnv
  actions: np.ndarray
  states: State

  def at(self, t: int) -> State:
    """The batched state after `t` steps, as numpy: leading (N_ENVS,) axis."""
    return jax.tree.map(lambda x: x[t], self.states)


def compile_jit(fn: Callable, *args) -> Callable:
  """`jax.jit(fn)` compiled for `args`, with COMPILER_OPTIONS on CPU."""
  options = COMPILER_OPTIONS if jax.default_backend() == "cpu" else {}
  return jax.jit(fn).lower(*args).compile(compiler_options=options)


def build(body: str) -> tuple[Jitted, Rollout]:
  """Makes the body's env, compiles its batched reset and step, and rolls it out."""
  env = make_env(body, arena="short")
  keys = reset_keys()
  reset = compile_jit(jax.vmap(env.reset), keys)
  state = reset(keys)
  actions = rollout_actions(body, env.action_size)
  step = compile_jit(jax.vmap(env.step), state, actions[0])
  states = [to_numpy(state)]
  for action in actions:
    state = step(state, action)
    states.append(to_numpy(state))
  return Jitted(env, reset, step), Rollout(env, actions, stack(states))


class Bodies:
  """Builds each body at most once, on worker threads, in the order first asked for."""

  def __init__(self, workers: int = min(2, os.cpu_count() or 1)):
    self._executor = concurrent.futures.ThreadPoolExecutor(workers, "build-body")
    self._lock = threading.Lock()
    self._builds: dict[str, concurrent.futures.Future] = {}

  def prefetch(self, names: Iterable[str]) -> None:
    """Starts building `names` in the background, in that order."""
    for name in names:
      self._future(name)

  def jitted(self, body: str) -> Jitted:
    """The body's env and its compiled batched reset and step (waits for the build)."""
    return self._future(body).result()[0]

  def rollout(self, body: str) -> Rollout:
    """The body's rollout of `N_STEPS` random-action steps from `reset_keys()`."""
    return self._future(body).result()[1]

  def close(self) -> None:
    """Drops builds not started yet and waits for the running ones."""
    self._executor.shutdown(wait=True, cancel_futures=True)

  def _future(self, body: str) -> concurrent.futures.Future:
    with self._lock:
      if body not in self._builds:
        self._builds[body] = self._executor.submit(build, body)
      return self._builds[body]
