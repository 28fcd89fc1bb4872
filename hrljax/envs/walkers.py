"""The walkers, chosen by name: Ball, Ant and their damaged variants, as MJCF fragments.

Every walker has a body named `torso` that carries the ray-caster sites and the sensor site;
its geoms sit in geom group `WALKER_GROUP`, which the rays exclude. Only spheres and capsules
are used, so every pair that can collide has an MJX collision function.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

WALKER_GROUP = 1
"""Geom group of every walker geom: drawn by the renderer, excluded by the rays."""

FLOOR_BIT = 1
"""contype bit of walker geoms that touch the floor."""
WALL_BIT = 2
"""contype bit of walker geoms that collide with the jutting walls' collision proxy."""
BOUND_BIT = 4
"""contype bit of walker geoms that collide with the side and end walls."""

LEG_NAMES = ("front_left", "front_right", "back_left", "back_right")
"""The Ant's legs, in the order of their actuators."""
_LEG_DIRS = {"front_left": (1, 1), "front_right": (1, -1),
             "back_left": (-1, 1), "back_right": (-1, -1)}


@dataclasses.dataclass(frozen=True)
class Walker:
  """A body, as the environment needs it.

  Attributes:
    name: the registry name.
    torso_xml: a function of the ray sites' XML returning the `<body name="torso">` element.
    actuator_xml: the `<actuator>` children.
    sensor_xml: the `<sensor>` children (velocimeter, gyro and maybe accelerometer).
    init_height: z of the torso at reset, metres.
    free_root: whether the torso has a free joint (else slide x/y/z and a yaw hinge).
    min_torso_height: the episode terminates when the torso's z drops below this (None: never).
    max_torso_height: the episode terminates when the torso's z rises above this (None: never).
    terminate_on_flip: the episode terminates when the torso's up axis points downwards.
    angle_joints: joints whose angles enter the proprioception.
    velocity_joints: joints whose velocities enter the proprioception.
    action_size: number of actuators.
  """

  name: str
  torso_xml: str
  actuator_xml: str
  sensor_xml: str
  init_height: float
  free_root: bool
  min_torso_height: float | None
  max_torso_height: float | None
  terminate_on_flip: bool
  angle_joints: tuple[str, ...]
  velocity_joints: tuple[str, ...]
  action_size: int

  @property
  def can_fall(self) -> bool:
    """Whether any of its bounds (torso too low, too high, flipped) can end an episode."""
    return (self.min_torso_height is not None or self.max_torso_height is not None
            or self.terminate_on_flip)


def ray_sites_xml(n_rays: int, fov_deg: float, z: float = 0.0) -> str:
  """Sites `ray_00`..`ray_{n-1}` at the torso origin, z axes fanned left (+y) to right.

  Args:
    n_rays: number of sites.
    fov_deg: angle between the first and the last site's z axis, degrees.
    z: height of the sites above the torso origin, metres.

  Returns:
    MJCF `<site>` elements; site i's z axis points at yaw fov/2 - i * fov/(n-1) in the torso
    frame, so `ray_00` is the leftmost and the last the rightmost.
  """
  half = math.radians(fov_deg) / 2.0
  angles = np.linspace(half, -half, n_rays)
  return "\n".join(
      f'<site name="ray_{i:02d}" pos="0 0 {z:g}" zaxis="{math.cos(a):.9f} {math.sin(a):.9f} 0"'
      f' size="0.01" group="4"/>' for i, a in enumerate(angles))


_SENSOR_SITE = '<site name="torso_site" pos="0 0 0" size="0.02" group="4"/>'


def ball(damaged: bool = False) -> Walker:
  """A rolling ball with a head: `roll` drives the ball about its axle, `steer` turns the head.

  The head frame (`torso`) slides freely in x, y and z and yaws about z; the ball hangs from it
  on a hinge along the head's y axis, so rolling moves the walker along the head's heading,
  like a unicycle. `damaged` inverts every actuator's gear.
  """
  r = 0.3
  gear = -1.0 if damaged else 1.0
  torso = f"""
<body name="torso" pos="0 0 {r}">
  <joint name="slide_x" type="slide" axis="1 0 0" damping="0.05"/>
  <joint name="slide_y" type="slide" axis="0 1 0" damping="0.05"/>
  <joint name="slide_z" type="slide" axis="0 0 1"/>
  <joint name="steer" type="hinge" axis="0 0 1" damping="0.25" armature="0.05"/>
  <geom name="head" type="sphere" size="0.12" pos="0 0 {r + 0.1:g}" mass="0.3"
        contype="0" conaffinity="0" group="{WALKER_GROUP}" rgba="0.9 0.5 0.2 1"/>
  <geom name="nose" type="sphere" size="0.04" pos="0.12 0 {r + 0.12:g}" mass="0.01"
        contype="0" conaffinity="0" group="{WALKER_GROUP}" rgba="0.1 0.1 0.1 1"/>
  {_SENSOR_SITE}
  {{rays}}
  <body name="ball">
    <joint name="roll" type="hinge" axis="0 1 0" damping="0.2" armature="0.02"/>
    <geom name="ball" type="sphere" size="{r}" mass="2.0" friction="1.0 0.05 0.01"
          contype="{FLOOR_BIT | WALL_BIT | BOUND_BIT}" conaffinity="0"
          group="{WALKER_GROUP}" rgba="0.8 0.3 0.2 1"/>
  </body>
</body>"""
  actuators = f"""
<motor name="roll" joint="roll" gear="{2.0 * gear:g}" ctrlrange="-1 1" ctrllimited="true"/>
<motor name="steer" joint="steer" gear="{1.0 * gear:g}" ctrlrange="-1 1" ctrllimited="true"/>"""
  sensors = """
<velocimeter name="velocimeter" site="torso_site"/>
<gyro name="gyro" site="torso_site"/>"""
  return Walker(
      name="damaged-ball" if damaged else "ball", torso_xml=torso, actuator_xml=actuators,
      sensor_xml=sensors, init_height=r, free_root=False, min_torso_height=None,
      max_torso_height=None, terminate_on_flip=False, angle_joints=(),
      velocity_joints=("roll", "steer"), action_size=2)


ANT_MAX_TORSO_HEIGHT = 1.0
"""z above which the Ant's torso ends the episode, metres, as in Gym's and Brax's Ant (the top of
their healthy z range). Its motors can throw it several metres up: without the bound it learns
to leap over the 1 m walls instead of going round them (measured on the CPU at 4M env steps:
the torso above 1 m in 12-16 of 16 held-out episodes per member, up to 6.3 m)."""

_ANT_STAND = 0.9
"""Ankle angle below horizontal at joint angle 0, radians: the Ant stands at qpos0."""


def _ant_leg_xml(leg: str, active: bool) -> str:
  """One Ant leg: hip (yaw) and ankle (pitch) hinges, or welded rigid when not `active`."""
  sx, sy = _LEG_DIRS[leg]
  u = np.array([sx, sy]) / math.sqrt(2.0)
  hip = 0.2 * math.sqrt(2.0) * u
  foot_len = 0.4 * math.sqrt(2.0)
  foot = np.array([*(foot_len * math.cos(_ANT_STAND) * u), -foot_len * math.sin(_ANT_STAND)])
  ankle_axis = (-u[1], u[0], 0.0)  # z x u: a positive angle lowers the foot on every leg
  hip_joint = (f'<joint name="hip_{leg}" type="hinge" axis="0 0 1" range="-0.52 0.52"'
               ' armature="1" damping="1"/>'
               if active else "")
  ankle_joint = (f'<joint name="ankle_{leg}" type="hinge" axis="{ankle_axis[0]:.9f} '
                 f'{ankle_axis[1]:.9f} 0" range="-0.35 0.35" armature="1" damping="1"/>' if active else "")
  rgba = "0.85 0.65 0.35 1" if active else "0.45 0.45 0.5 1"
  return f"""
  <body name="{leg}_thigh" pos="0 0 0">
    <geom name="{leg}_aux" type="capsule" fromto="0 0 0 {hip[0]:.9f} {hip[1]:.9f} 0" size="0.08"
          density="5" contype="0" conaffinity="0" group="{WALKER_GROUP}" rgba="{rgba}"/>
    <body name="{leg}_hip" pos="{hip[0]:.9f} {hip[1]:.9f} 0">
      {hip_joint}
      <geom name="{leg}_upper" type="capsule" fromto="0 0 0 {hip[0]:.9f} {hip[1]:.9f} 0"
            size="0.08" density="5" contype="0" conaffinity="0" group="{WALKER_GROUP}"
            rgba="{rgba}"/>
      <body name="{leg}_shin" pos="{hip[0]:.9f} {hip[1]:.9f} 0">
        {ankle_joint}
        <geom name="{leg}_lower" type="capsule"
              fromto="0 0 0 {foot[0]:.9f} {foot[1]:.9f} {foot[2]:.9f}" size="0.08"
              density="5" contype="0" conaffinity="0" group="{WALKER_GROUP}" rgba="{rgba}"/>
        <geom name="{leg}_foot" type="sphere" pos="{foot[0]:.9f} {foot[1]:.9f} {foot[2]:.9f}"
              size="0.08" mass="0" contype="{FLOOR_BIT | WALL_BIT}" conaffinity="0"
              group="{WALKER_GROUP}" rgba="{rgba}"/>
      </body>
    </body>
  </body>"""


def ant(kept_legs: tuple[str, ...] = LEG_NAMES, name: str = "ant") -> Walker:
  """The quadruped Ant: a sphere torso and four two-hinge legs driven by torque motors.

  Args:
    kept_legs: legs that keep their joints and motors; the others are welded rigid at their
      standing pose (no joints, no actuators).
    name: the registry name.
  """
  legs = "".join(_ant_leg_xml(leg, leg in kept_legs) for leg in LEG_NAMES)
  torso = f"""
<body name="torso" pos="0 0 0.6">
  <freejoint name="root"/>
  <geom name="torso_geom" type="sphere" size="0.25" density="5.0"
        contype="{WALL_BIT | BOUND_BIT}" conaffinity="0" group="{WALKER_GROUP}"
        rgba="0.85 0.65 0.35 1"/>
  <geom name="nose" type="sphere" size="0.05" pos="0.25 0 0.05" mass="0"
        contype="0" conaffinity="0" group="{WALKER_GROUP}" rgba="0.1 0.1 0.1 1"/>
  {_SENSOR_SITE}
  {{rays}}
  {legs}
</body>"""
  kept = [leg for leg in LEG_NAMES if leg in kept_legs]
  actuators = "".join(
      f'<motor name="{kind}_{leg}" joint="{kind}_{leg}" gear="150" ctrlrange="-1 1" '
      f'ctrllimited="true"/>' for leg in kept for kind in ("hip", "ankle"))
  sensors = """
<velocimeter name="velocimeter" site="torso_site"/>
<gyro name="gyro" site="torso_site"/>
<accelerometer name="accelerometer" site="torso_site"/>"""
  joints = tuple(f"{kind}_{leg}" for leg in kept for kind in ("hip", "ankle"))
  return Walker(
      name=name, torso_xml=torso, actuator_xml=actuators, sensor_xml=sensors, init_height=0.6,
      free_root=True, min_torso_height=0.27, max_torso_height=ANT_MAX_TORSO_HEIGHT,
      terminate_on_flip=True, angle_joints=joints, velocity_joints=joints,
      action_size=len(joints))


WALKERS = {
    "ball": lambda: ball(False),
    "damaged-ball": lambda: ball(True),
    "ant": lambda: ant(),
    "ant-3legs": lambda: ant(("front_left", "front_right", "back_left"), "ant-3legs"),
    "ant-2legs": lambda: ant(("front_left", "front_right"), "ant-2legs"),
    "ant-1leg": lambda: ant(("front_left",), "ant-1leg"),
}
"""Every body the environment builds, by name."""


def get_walker(name: str) -> Walker:
  """Returns the walker called `name`; raises ValueError listing the valid names."""
  if name not in WALKERS:
    raise ValueError(f"unknown body {name!r}; valid bodies: {', '.join(WALKERS)}")
  return WALKERS[name]()
