"""The walls-corridor environment: arena, walkers, rays, minimap and the MJX env itself."""

from __future__ import annotations

import dataclasses

from hrljax.envs.config import ARENAS, ArenaConfig, ArenaName, EnvConfig
from hrljax.envs.corridor import CorridorEnv, EnvInfo, Obs, State
from hrljax.envs.walkers import WALKERS, get_walker

BODIES = tuple(WALKERS)
"""Every body name `make_env` accepts."""


def make_config(arena: str | ArenaConfig = "full", **overrides) -> EnvConfig:
  """An `EnvConfig` on a named ('full', 'short') or given arena, with fields overridden.

  Raises:
    ValueError: on an unknown arena name or config field, or an inconsistent config.
  """
  if isinstance(arena, str):
    if arena not in ARENAS:
      raise ValueError(f"unknown arena {arena!r}; valid arenas: {', '.join(ARENAS)}")
    arena = ARENAS[arena]
  fields = {f.name for f in dataclasses.fields(EnvConfig)} - {"arena"}
  unknown = sorted(set(overrides) - fields)
  if unknown:
    raise ValueError(f"unknown env config field(s) {', '.join(unknown)}; valid: "
                     f"{', '.join(sorted(fields))}")
  cfg = EnvConfig(arena=arena, **overrides)
  cfg.validate()
  return cfg


def make_env(body: str, layouts: str = "train", config: EnvConfig | None = None,
             batch_size: int = 1, **overrides) -> CorridorEnv:
  """Builds the corridor env with the walker called `body`.

  Args:
    body: one of `BODIES`.
    layouts: 'train' draws layouts from the training pool, 'eval' from the held-out pool,
      'fresh' from a third pool that training never uses (`arena.SPLITS`).
    config: a full config; when given, `overrides` must be empty.
    batch_size: how many envs one `jax.vmap` steps together (Warp physics sizes its contact
      pool for them; see `CorridorEnv`).
    **overrides: `arena` ('full', 'short' or an `ArenaConfig`) and any `EnvConfig` field.

  Raises:
    ValueError: on an unknown body, arena or field, listing the valid ones, or an invalid
      config (validated here, once: `CorridorEnv` takes a valid one).
  """
  walker = get_walker(body)
  if config is None:
    config = make_config(**overrides)
  elif overrides:
    raise ValueError("give either config or overrides, not both")
  else:
    config.validate()
  return CorridorEnv(config, walker, layouts, batch_size)


__all__ = ["ARENAS", "ArenaConfig", "ArenaName", "BODIES", "CorridorEnv", "EnvConfig", "EnvInfo",
           "Obs", "State", "make_config", "make_env"]
