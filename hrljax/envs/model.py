"""Builds the compiled MuJoCo model of the corridor with one walker in it.

What the rays see and what the walker hits are separate geoms:
- group 0, seen by the rays: the floor (which also collides), and, never colliding, the side
  and end wall boxes and one mocap box per jutting wall;
- group 3, invisible (alpha 0) and not seen by the rays, colliding: four planes bounding the
  corridor and a single mocap box, the *proxy*, that the env moves onto the jutting wall nearest
  the walker. Walls stand at least `spacing_range[0]` apart, far more than any walker's reach,
  so one proxy gives the same contacts as eight colliding walls at a fraction of the solver cost.
"""

from __future__ import annotations

import mujoco

from hrljax.envs.config import EnvConfig
from hrljax.envs.walkers import BOUND_BIT, FLOOR_BIT, WALL_BIT, Walker, ray_sites_xml

ARENA_GROUP = 0
"""Geom group of everything the rays see."""
COLLISION_GROUP = 3
"""Geom group of the invisible colliders (bounding planes, wall proxy)."""
SIDE_WALL_THICKNESS = 1.0
"""Thickness of the side wall boxes: thick enough to hide a wall box slid into them."""


def ray_geomgroup() -> tuple[int, ...]:
  """The 6-entry geom-group mask of the rays: the arena's group only."""
  return tuple(int(g == ARENA_GROUP) for g in range(6))


def _arena_xml(cfg: EnvConfig) -> str:
  """World-body geoms and bodies of the corridor."""
  a = cfg.arena
  half_w, t, h = a.width / 2.0, a.wall_thickness, a.wall_height
  length = a.course_length - a.back_wall_x
  cx = (a.course_length + a.back_wall_x) / 2.0
  side_y = half_w + SIDE_WALL_THICKNESS / 2.0
  side_half = (length / 2.0 + t, SIDE_WALL_THICKNESS / 2.0, h / 2.0)
  end_half = (t / 2.0, half_w + SIDE_WALL_THICKNESS, h / 2.0)
  seen = f'contype="0" conaffinity="0" group="{ARENA_GROUP}" material="wall"'
  hidden = f'contype="0" group="{COLLISION_GROUP}" rgba="0 0 0 0"'
  box = lambda s: f"{s[0]:g} {s[1]:g} {s[2]:g}"
  walls = "\n".join(
      f'<body name="wall_{i}" mocap="true" pos="{a.first_wall_gap_range[0] + 5.0 * i:g} 0 {h / 2:g}">'
      f'<geom name="wall_{i}" type="box" size="{t / 2:g} {a.wall_length / 2:g} {h / 2:g}" {seen}/>'
      f'</body>' for i in range(a.n_walls))
  return f"""
<light name="sun" directional="true" pos="0 0 10" dir="0.3 0.2 -1" diffuse="0.8 0.8 0.8"/>
<geom name="floor" type="plane" pos="{cx:g} 0 0" size="{length / 2 + 5:g} {half_w + 5:g} 0.1"
      material="floor" contype="0" conaffinity="{FLOOR_BIT}" group="{ARENA_GROUP}"/>
<geom name="side_left" type="box" pos="{cx:g} {side_y:g} {h / 2:g}" size="{box(side_half)}" {seen}/>
<geom name="side_right" type="box" pos="{cx:g} {-side_y:g} {h / 2:g}" size="{box(side_half)}" {seen}/>
<geom name="end_back" type="box" pos="{a.back_wall_x - t / 2:g} 0 {h / 2:g}" size="{box(end_half)}" {seen}/>
<geom name="end_front" type="box" pos="{a.course_length + t / 2:g} 0 {h / 2:g}" size="{box(end_half)}" {seen}/>
<geom name="bound_left" type="plane" pos="{cx:g} {half_w:g} 0" zaxis="0 -1 0" size="0 0 0.1"
      conaffinity="{BOUND_BIT}" {hidden}/>
<geom name="bound_right" type="plane" pos="{cx:g} {-half_w:g} 0" zaxis="0 1 0" size="0 0 0.1"
      conaffinity="{BOUND_BIT}" {hidden}/>
<geom name="bound_back" type="plane" pos="{a.back_wall_x:g} 0 0" zaxis="1 0 0" size="0 0 0.1"
      conaffinity="{BOUND_BIT}" {hidden}/>
<geom name="bound_front" type="plane" pos="{a.course_length:g} 0 0" zaxis="-1 0 0" size="0 0 0.1"
      conaffinity="{BOUND_BIT}" {hidden}/>
{walls}
<body name="wall_proxy" mocap="true" pos="{a.first_wall_gap_range[0]:g} 0 {h / 2:g}">
  <geom name="wall_proxy" type="box" size="{t / 2:g} {a.wall_length / 2:g} {h / 2:g}"
        conaffinity="{WALL_BIT}" {hidden}/>
</body>"""


def physics_xml(cfg: EnvConfig) -> str:
  """The MJCF compiler, solver options and geom defaults every model of `cfg` shares."""
  return f"""
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="{cfg.timestep:g}" iterations="{cfg.solver_iterations}"
          ls_iterations="{cfg.ls_iterations}" solver="Newton">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <geom condim="3" friction="1 0.5 0.5" solref="0.02 1"/>
  </default>"""


def build_xml(cfg: EnvConfig, walker: Walker) -> str:
  """The MJCF text of the corridor with `walker` at the start."""
  torso = walker.torso_xml.replace("{rays}", ray_sites_xml(cfg.n_rays, cfg.ray_fov_deg))
  return f"""
<mujoco model="walls_corridor_{walker.name}">{physics_xml(cfg)}
  <visual><global offwidth="1280" offheight="720"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.3 0.35 0.4"
             width="256" height="256" mark="edge" markrgb="0.5 0.55 0.6"/>
    <material name="floor" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.1"/>
    <material name="wall" rgba="0.75 0.78 0.85 1"/>
  </asset>
  <worldbody>
    {_arena_xml(cfg)}
    {torso}
  </worldbody>
  <actuator>{walker.actuator_xml}</actuator>
  <sensor>{walker.sensor_xml}</sensor>
</mujoco>"""


def build_model(cfg: EnvConfig, walker: Walker) -> mujoco.MjModel:
  """Compiles the corridor with `walker`; raises ValueError if MuJoCo rejects it."""
  try:
    return mujoco.MjModel.from_xml_string(build_xml(cfg, walker))
  except ValueError as e:
    raise ValueError(f"could not compile the {walker.name} corridor: {e}") from None
