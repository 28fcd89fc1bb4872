"""Frozen configuration of the benchmark; `python -m hrljax.bench --help` is generated from it."""

from __future__ import annotations

import dataclasses
import typing
from typing import Literal

from hrljax.envs.config import ArenaName, Physics

Part = Literal["floor", "a", "b", "c", "d"]
PARTS: tuple[str, ...] = typing.get_args(Part)
"""What can be measured, in the order it runs: `floor` the bare walker on a flat floor, `a` the
walls physics alone, `b` the full env step (rays, minimap), `c` our HRL training step, `d` Brax's
PPO on the same env."""

PART_LABELS = {
    "floor": "bare walker, flat floor (physics)",
    "a": "(a) walls corridor physics",
    "b": "(b) full env step (rays + minimap)",
    "c": "(c) HRL training step (2 PPO updates)",
    "d": "(d) Brax PPO, flat MLP, same env",
}
"""How each part is named in the tables."""


@dataclasses.dataclass(frozen=True)
class Target:
  """A throughput ratio and the value it should reach.

  Attributes:
    num: the part whose env steps/s is the numerator.
    den: the part whose env steps/s is the denominator.
    minimum: the ratio should be at least this.
    body_prefix: the target is set for the bodies whose name starts with this ('' for all).
  """

  num: str
  den: str
  minimum: float
  body_prefix: str = ""

  @property
  def name(self) -> str:
    """'num/den', e.g. 'b/a'."""
    return f"{self.num}/{self.den}"


TARGETS = (Target("b", "a", 0.9), Target("c", "a", 0.6), Target("c", "d", 1.0),
           Target("a", "floor", 0.8, body_prefix="ant"))
"""The ratios the issue asks for; they are targets on one GPU at `TARGET_MIN_ENVS` envs or more.
(a)/floor is set for the Ant only: the Ball's own physics is so cheap (one floor contact) that
the corridor's five wall and bound contacts dominate its cost; it is printed as information."""

TARGET_MIN_ENVS = 4096
"""Targets apply on a GPU at this many envs or more; elsewhere they are printed for information."""


@dataclasses.dataclass(frozen=True)
class PopulationTarget:
  """A figure of the population of `POPULATION_TARGET_SIZE` over that of one, at equal envs per
  member, and the bound it should keep.

  Attributes:
    metric: 'env_steps_per_s' (over all members) or 'compile_s'.
    bound: the ratio's bound.
    at_most: whether the ratio should be at most `bound` (else at least).
  """

  metric: Literal["env_steps_per_s", "compile_s"]
  bound: float
  at_most: bool = False

  def passes(self, value: float) -> bool:
    """Whether `value` keeps the bound."""
    return value <= self.bound if self.at_most else value >= self.bound


POPULATION_TARGETS = (PopulationTarget("env_steps_per_s", 2.5),
                      PopulationTarget("compile_s", 1.3, at_most=True))
"""Five members in one jitted step should give at least 2.5x the env steps/s of one member and
compile in at most 1.3x its time. They are targets on one GPU; other sizes P and other
backends print the ratios for information."""

POPULATION_TARGET_SIZE = 5
"""The population size P the `POPULATION_TARGETS` are set for (over P = 1)."""

_CPU_DEFAULTS = dict(num_envs=(64,), arena="short", steps=10, reps=5)
_GPU_DEFAULTS = dict(num_envs=(1024, 4096), arena="full", steps=100, reps=5)


@dataclasses.dataclass(frozen=True)
class BenchConfig:
  """One benchmark run. Fields left at None get a default for the backend (CPU: small, for CI).

  Attributes:
    body: the walker (see `hrljax.envs.BODIES`).
    num_envs: parallel envs; several sweep the cost. Default: 64 on CPU, 1024 4096 on GPU.
    parts: which parts to measure (see `PARTS`); they always run in the order of `PARTS`.
    arena: the corridor preset. Default: 'short' on CPU, 'full' on GPU.
    physics: MJX's implementation every part steps: 'jax' or 'warp' (MuJoCo Warp, the optional
      extra; docs/warp.md). Its contact pool is sized for the largest `num_envs`.
    steps: env steps per timed call of `floor`, (a) and (b). Default: 10 on CPU, 100 on GPU.
    reps: timed calls (after two warm-up calls); the median is reported. Default: 5.
    brax_updates_per_epoch: PPO updates (one rollout of num_envs x unroll_length steps each)
      in one jitted Brax training epoch; one epoch is one timed repetition of (d).
    seed: seeds env keys, actions and parameters.
    out: path prefix of the JSON and markdown results (`.json`, `.md` are appended).
      Default: results/bench-<body>-<device kind>-<date>.
    profile: if set, a jax.profiler trace of (b) and (c) is written under this folder, after
      (and apart from) the timed calls: two more calls, in <profile>/<part>-<num envs>/.
    timing_lock: if set, a file whose exclusive flock every part holds around its warm-up and
      timed calls (compiles stay outside): several benchmark processes sharing one device then
      time one at a time while the others compile (`experiments/gpu_bench.sh` runs so).
    populations: if set, (c) is measured as populations of these sizes P instead of one
      trainer (so also if `population_search` is set): `Population(make_train(cfg), P).update`,
      P members of num_envs envs each (P = 1 is the step `make train` runs for one seed).
      Needs part c.
    population_search: if above 0, after the `populations` rows (c) is measured at doubling P
      (from twice the largest that ran, or 1) up to at most this P, until one fails (out of
      device memory, say); the largest P that ran is reported. Off (0) by default: every size
      costs a compile.
    devices: if above 0, (c) is also measured over this many local devices at each num_envs
      (the global batch, a multiple of it), against one device at its share
      (`hrljax.bench.scaling`): env steps/s per device and scaling efficiency. 1 measures the
      placed step on a one-device mesh against today's. Off (0) by default.
  """

  body: str = "ball"
  num_envs: tuple[int, ...] | None = None
  parts: tuple[Part, ...] = PARTS
  arena: ArenaName | None = None
  physics: Physics = "jax"
  steps: int | None = None
  reps: int | None = None
  brax_updates_per_epoch: int = 1
  seed: int = 0
  out: str | None = None
  profile: str | None = None
  timing_lock: str | None = None
  populations: tuple[int, ...] = ()
  population_search: int = 0
  devices: int = 0

  def resolved(self, backend: str) -> BenchConfig:
    """This config with every None field set to the default of `backend` ('cpu', 'gpu', ...)."""
    defaults = _CPU_DEFAULTS if backend == "cpu" else _GPU_DEFAULTS
    return dataclasses.replace(
        self, **{k: v for k, v in defaults.items() if getattr(self, k) is None})

  @property
  def ordered_parts(self) -> tuple[str, ...]:
    """The selected parts in run order, each once."""
    return tuple(p for p in PARTS if p in self.parts)

  @property
  def measures_populations(self) -> bool:
    """Whether (c) is measured as populations (`populations` or `population_search` set)."""
    return bool(self.populations or self.population_search)

  @property
  def ordered_populations(self) -> tuple[int, ...]:
    """The population sizes in run order (increasing), each once."""
    return tuple(sorted(set(self.populations)))

  def validate(self) -> None:
    """Raises ValueError with a one-line message on bad input (call on a resolved config)."""
    from hrljax.envs import BODIES
    if self.body not in BODIES:
      raise ValueError(f"unknown body {self.body!r}; valid bodies: {', '.join(BODIES)}")
    unknown = sorted(set(self.parts) - set(PARTS))
    if unknown or not self.parts:
      raise ValueError(f"parts must be some of {' '.join(PARTS)}, got {' '.join(self.parts)}")
    if not self.num_envs or min(self.num_envs) < 1:
      raise ValueError(f"num_envs must be positive, got {self.num_envs}")
    for name in ("steps", "reps", "brax_updates_per_epoch"):
      if getattr(self, name) < 1:
        raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
    if self.populations and min(self.populations) < 1:
      raise ValueError(f"populations must be positive, got "
                       f"{' '.join(map(str, self.populations))}")
    if self.population_search < 0:
      raise ValueError(f"population_search must be >= 0 (0: off), got {self.population_search}")
    if self.devices < 0:
      raise ValueError(f"devices must be >= 0 (0: off), got {self.devices}")
    if self.devices and any(n % self.devices for n in self.num_envs):
      raise ValueError(f"--devices {self.devices} does not divide num_envs "
                       f"{' '.join(map(str, self.num_envs))}")
    if self.measures_populations and "c" not in self.parts:
      raise ValueError("populations and population_search measure part c: add c to parts")
