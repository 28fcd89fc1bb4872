"""The timed functions of the floor reference, (a) and (b): random actions, `vmap` over envs,
`lax.scan` over a fixed number of env steps. Each is `carry -> (carry, aux)` for `measure`."""

from __future__ import annotations

import functools
from typing import Any, Callable

import jax
from flax import struct
from mujoco import mjx

from hrljax.bench.floor import FloorEnv
from hrljax.bench.timing import named
from hrljax.envs.corridor import CorridorEnv


@struct.dataclass
class RandomRollout:
  """The carry of a random-action rollout.

  Attributes:
    state: the batched env state (any pytree with a leading env axis).
    key: draws the actions.
  """

  state: Any
  key: jax.Array


@struct.dataclass
class Physics:
  """What the walls physics alone carries for one env.

  Attributes:
    data: the `mjx.Data`.
    layout: () int32 layout index (places the wall proxy).
  """

  data: mjx.Data
  layout: jax.Array


def random_rollout(step: Callable[[Any, jax.Array], Any], num_envs: int, action_size: int,
                   n_steps: int, carry: RandomRollout) -> tuple[RandomRollout, tuple]:
  """`n_steps` calls of the batched `step(state, action)` with actions uniform in [-1, 1]."""

  def body(c: RandomRollout, _) -> tuple[RandomRollout, None]:
    with jax.named_scope("random_actions"):
      key, key_action = jax.random.split(c.key)
      action = jax.random.uniform(key_action, (num_envs, action_size), minval=-1.0, maxval=1.0)
    return RandomRollout(state=step(c.state, action), key=key), None

  carry, _ = jax.lax.scan(body, carry, length=n_steps)
  return carry, ()


def _walls_physics(env: CorridorEnv, p: Physics, action: jax.Array) -> Physics:
  return p.replace(data=env.physics_step(p.data, action, p.layout))


def walls_physics_rollout(env: CorridorEnv, num_envs: int, n_steps: int) -> Callable:
  """(a): `env.physics_step` alone (walls, contacts, substeps; no rays, minimap, rewards)."""
  step = jax.vmap(named("walls_physics", functools.partial(_walls_physics, env)))
  return functools.partial(random_rollout, step, num_envs, env.action_size, n_steps)


def env_step_rollout(env: CorridorEnv, num_envs: int, n_steps: int) -> Callable:
  """(b): the full `env.step` (physics, rays, minimap, rewards, auto-reset)."""
  return functools.partial(random_rollout, jax.vmap(named("env_step", env.step)), num_envs,
                           env.action_size, n_steps)


def floor_rollout(floor: FloorEnv, num_envs: int, n_steps: int) -> Callable:
  """The reference: `floor.physics_step`."""
  return functools.partial(random_rollout, jax.vmap(named("floor_physics", floor.physics_step)),
                           num_envs, floor.action_size, n_steps)


def first_carry(state: Any, seed: int) -> RandomRollout:
  """The rollout carry of a batched `state`, with an action key from `seed`."""
  return RandomRollout(state=state, key=jax.random.fold_in(jax.random.PRNGKey(seed), 1))
