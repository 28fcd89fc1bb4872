"""The reference: the same walker on a bare flat floor, with the corridor's solver and substeps.

The MJCF is put together from `hrljax.envs.walkers` pieces and the corridor's compiler, option
and default blocks (`tests/bench` checks they match the corridor's compiled model), without the
corridor's walls, bounding planes or wall proxy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from hrljax.envs.config import EnvConfig
from hrljax.envs.model import physics_xml
from hrljax.envs.substeps import Substeps
from hrljax.envs.walkers import FLOOR_BIT, Walker, ray_sites_xml


def floor_xml(cfg: EnvConfig, walker: Walker) -> str:
  """MJCF of `walker` (ray sites included) on an infinite plane, with the corridor's options."""
  torso = walker.torso_xml.replace("{rays}", ray_sites_xml(cfg.n_rays, cfg.ray_fov_deg))
  return f"""
<mujoco model="floor_{walker.name}">{physics_xml(cfg)}
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1" contype="0" conaffinity="{FLOOR_BIT}"/>
    {torso}
  </worldbody>
  <actuator>{walker.actuator_xml}</actuator>
  <sensor>{walker.sensor_xml}</sensor>
</mujoco>"""


def build_floor(cfg: EnvConfig, walker: Walker) -> mujoco.MjModel:
  """Compiles `floor_xml`."""
  return mujoco.MjModel.from_xml_string(floor_xml(cfg, walker))


class FloorEnv:
  """Physics only: `physics_step` is the corridor's without the wall proxy (in `cfg.physics`;
  `batch_size` as `CorridorEnv`'s).

  Attributes:
    mj_model: the compiled model.
    mjx_model: the same on the device.
    substeps: the physics of one env step (`Substeps`).
    action_size: number of actuators.
    n_substeps: physics steps per env step.
  """

  def __init__(self, cfg: EnvConfig, walker: Walker, batch_size: int = 1):
    self.mj_model = build_floor(cfg, walker)
    self.substeps = Substeps(self.mj_model, cfg.n_substeps, cfg.physics, batch_size)
    self.mjx_model = self.substeps.model
    self.action_size = walker.action_size
    self.n_substeps = cfg.n_substeps

  def start(self) -> mjx.Data:
    """mjx.Data at the model's reference pose, kinematics computed."""
    return mjx.forward(self.mjx_model, self.substeps.make_data())

  def physics_step(self, data: mjx.Data, action: jax.Array) -> mjx.Data:
    """`n_substeps` physics steps with controls `action` (action_size,) clipped to [-1, 1], as
    the corridor's (`Substeps`: sensors computed in the last one only)."""
    return self.substeps(data.replace(ctrl=jnp.clip(action, -1.0, 1.0)))
