"""Frozen configuration of the walls-corridor environment.

Every number of the arena, the sensors and the physics is a field here; sizes that follow from
them (wall count, minimap shape, substeps) are properties, never stored twice.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import typing
from typing import Literal


def check_choices(cfg, prefix: str = "") -> None:
  """Raises ValueError naming the first `Literal` field of the dataclass `cfg` (also one that
  may be None) whose value is none of its choices; `prefix` is put before the field's name."""
  for name, hint in typing.get_type_hints(type(cfg)).items():
    options = [a for a in typing.get_args(hint) if typing.get_origin(a) is Literal]
    if typing.get_origin(hint) is Literal:
      options = [hint]
    if not options:
      continue
    choices = typing.get_args(options[0]) + ((None,) if type(None) in typing.get_args(hint)
                                              else ())
    value = getattr(cfg, name)
    if value not in choices:
      raise ValueError(f"{prefix}{name} must be one of {', '.join(map(repr, choices))}, got "
                       f"{value!r}")


def check_range(name: str, value: float, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> None:
  """Raises ValueError naming `name` unless `value` is finite and lies within the bounds
  (inclusive, or exclusive where `*_open`; None: unbounded)."""
  ok = isinstance(value, (int, float)) and math.isfinite(value)
  ok = ok and (low is None or (value > low if low_open else value >= low))
  ok = ok and (high is None or (value < high if high_open else value <= high))
  if not ok:
    lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
    hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
    bounds = " and ".join(b for b in (lo, hi) if b) or "finite"
    raise ValueError(f"{name} must be {bounds}, got {value}")


@dataclasses.dataclass(frozen=True)
class ArenaConfig:
  """The corridor and the distribution its wall layouts are drawn from (metres).

  The corridor runs along +x from a back wall at `back_wall_x` to an end wall at
  `course_length`; it spans y in [-width/2, width/2]. Walls jut out alternately from the left
  (+y) and right (-y) side walls, each covering a fraction of the width drawn from
  `coverage_range`; the first stands `first_wall_gap_range` ahead of the start, the next ones
  `spacing_range` apart.
  """

  n_walls: int = 8
  width: float = 6.0
  wall_thickness: float = 0.2
  wall_height: float = 1.0
  coverage_range: tuple[float, float] = (0.60, 0.75)
  spacing_range: tuple[float, float] = (4.0, 6.0)
  first_wall_gap_range: tuple[float, float] = (3.0, 4.0)
  course_length: float = 50.0
  back_wall_x: float = -2.0
  goal_margin: float = 2.0
  layout: Literal["random", "fixed"] = "random"
  layout_seed: int = 0
  train_pool_size: int = 1024
  eval_pool_size: int = 128

  @property
  def goal_x(self) -> float:
    """x coordinate whose crossing ends the episode with success."""
    return self.course_length - self.goal_margin

  @property
  def wall_length(self) -> float:
    """Length (along y) of every jutting wall box: long enough for the widest coverage."""
    return self.coverage_range[1] * self.width

  @property
  def last_wall_max_x(self) -> float:
    """The furthest x at which the last wall can stand."""
    return self.first_wall_gap_range[1] + (self.n_walls - 1) * self.spacing_range[1]

  def validate(self, prefix: str = "") -> None:
    """Raises ValueError with a one-line message, naming the field (after `prefix`), if the
    arena cannot be built."""
    check_choices(self, prefix)
    for name in ("width", "wall_thickness", "wall_height", "course_length"):
      check_range(prefix + name, getattr(self, name), 0.0, low_open=True)
    check_range(prefix + "goal_margin", self.goal_margin, 0.0)
    lo, hi = self.coverage_range
    if not 0.0 < lo <= hi < 1.0:
      raise ValueError(f"{prefix}coverage_range must satisfy 0 < lo <= hi < 1, got "
                       f"{self.coverage_range}")
    for name in ("spacing_range", "first_wall_gap_range"):
      a, b = getattr(self, name)
      if not 0.0 < a <= b:
        raise ValueError(f"{prefix}{name} must satisfy 0 < lo <= hi, got {(a, b)}")
    if self.n_walls < 1:
      raise ValueError(f"{prefix}n_walls must be at least 1, got {self.n_walls}")
    if self.last_wall_max_x + self.wall_thickness >= self.goal_x:
      raise ValueError(
          f"the last wall can stand at x={self.last_wall_max_x:g}, past the goal at "
          f"x={self.goal_x:g}: lengthen course_length or shorten spacing_range")
    if self.back_wall_x >= 0.0:
      raise ValueError(f"{prefix}back_wall_x must lie behind the start (x < 0), got "
                       f"{self.back_wall_x}")
    if min(self.train_pool_size, self.eval_pool_size) < 1:
      raise ValueError(f"{prefix}train_pool_size and {prefix}eval_pool_size must be at least 1")


SHORT_ARENA = ArenaConfig(n_walls=3, course_length=20.0, train_pool_size=256, eval_pool_size=64)
"""Three walls on a 20 m course: for quick CPU runs."""

ArenaName = Literal["full", "short"]
"""The arena presets' names (`ARENAS`)."""

ARENAS: dict[str, ArenaConfig] = {"full": ArenaConfig(), "short": SHORT_ARENA}
assert tuple(ARENAS) == typing.get_args(ArenaName)

Physics = Literal["jax", "warp"]
"""MJX's implementations: 'jax' (MJX in JAX) and 'warp' (MuJoCo Warp through MJX's FFI)."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
  """Everything the environment needs besides the body's name.

  Attributes:
    arena: the corridor and its layout distribution.
    control_dt: seconds per env step (one policy action).
    timestep: physics timestep in seconds; `control_dt` must be a whole multiple of it.
    solver_iterations: Newton iterations of MuJoCo's constraint solver per physics step.
    ls_iterations: line-search iterations per Newton iteration.
    time_limit: env steps before truncation (1000 steps = 50 s).
    n_rays: number of egocentric rays, spread evenly over `ray_fov_deg`, leftmost first.
    ray_fov_deg: horizontal field of view of the ray fan, in degrees.
    ray_max: range of a ray in metres; a ray that hits nothing reads this.
    minimap_cell: side of a minimap cell in metres.
    minimap_length: length of the minimap window along x in metres.
    minimap_back_fraction: where the walker sits in the window, from its back edge.
    minimap_mark_radius: the walker's mark spans (2r+1) x (2r+1) cells.
    forward_reward_weight: task reward per m/s of velocity along x.
    init_pos_noise: half-width of the uniform noise on the start position (x, y), metres.
    init_heading_noise: half-width of the uniform noise on the start heading, radians.
    init_joint_noise: half-width of the uniform noise on the body's joint angles, radians.
    physics: MJX's implementation: 'jax' (MJX in JAX) or 'warp' (MuJoCo Warp, which needs
      warp-lang: `pip install -e '.[warp]'`; see docs/warp.md).
  """

  arena: ArenaConfig = ArenaConfig()
  control_dt: float = 0.05
  timestep: float = 0.01
  solver_iterations: int = 1
  ls_iterations: int = 4
  time_limit: int = 1000
  n_rays: int = 60
  ray_fov_deg: float = 120.0
  ray_max: float = 10.0
  minimap_cell: float = 0.25
  minimap_length: float = 16.0
  minimap_back_fraction: float = 0.25
  minimap_mark_radius: int = 1
  forward_reward_weight: float = 1.0
  init_pos_noise: float = 0.1
  init_heading_noise: float = 0.1
  init_joint_noise: float = 0.1
  physics: Physics = "jax"

  @property
  def n_substeps(self) -> int:
    """Physics steps per env step."""
    return int(round(self.control_dt / self.timestep))

  @property
  def minimap_shape(self) -> tuple[int, int]:
    """(H, W): rows across the corridor width (row 0 at +y), columns along x."""
    return (int(round(self.arena.width / self.minimap_cell)),
            int(round(self.minimap_length / self.minimap_cell)))

  @property
  def minimap_back_cells(self) -> int:
    """Column of the walker's mark within the window."""
    return int(round(self.minimap_shape[1] * self.minimap_back_fraction))

  def validate(self, prefix: str = "") -> None:
    """Raises ValueError with a one-line message, naming the field (after `prefix`), if the
    config is inconsistent."""
    self.arena.validate(prefix + "arena.")
    check_choices(self, prefix)
    if self.physics == "warp" and importlib.util.find_spec("warp") is None:
      raise ValueError(f"{prefix}physics='warp' needs warp-lang: pip install -e '.[warp]'")
    for name in ("control_dt", "timestep", "minimap_cell", "minimap_length"):
      check_range(prefix + name, getattr(self, name), 0.0, low_open=True)
    for name in ("solver_iterations", "ls_iterations"):
      check_range(prefix + name, getattr(self, name), 1)
    check_range(prefix + "minimap_back_fraction", self.minimap_back_fraction, 0.0, 1.0,
                high_open=True)
    check_range(prefix + "minimap_mark_radius", self.minimap_mark_radius, 0)
    check_range(prefix + "forward_reward_weight", self.forward_reward_weight)
    for name in ("init_pos_noise", "init_heading_noise", "init_joint_noise"):
      check_range(prefix + name, getattr(self, name), 0.0)
    if not math.isclose(self.n_substeps * self.timestep, self.control_dt, rel_tol=1e-6):
      raise ValueError(f"{prefix}control_dt={self.control_dt} is not a whole multiple of "
                       f"timestep={self.timestep}")
    if self.n_rays < 2:
      raise ValueError(f"{prefix}n_rays must be at least 2, got {self.n_rays}")
    if not 0.0 < self.ray_fov_deg < 360.0:
      raise ValueError(f"{prefix}ray_fov_deg must lie in (0, 360), got {self.ray_fov_deg}")
    cells = self.arena.width / self.minimap_cell
    if abs(cells - round(cells)) > 1e-6:
      raise ValueError(f"arena width {self.arena.width} is not a whole number of "
                       f"minimap cells of {self.minimap_cell}")
    if self.time_limit < 1 or self.ray_max <= 0.0:
      raise ValueError(f"{prefix}time_limit and {prefix}ray_max must be positive")
