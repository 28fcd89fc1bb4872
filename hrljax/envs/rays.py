"""Egocentric ray casting: one `mjx.ray` per ray-caster site, along the site's z axis."""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx


def cast_rays(m: mjx.Model, d: mjx.Data, site_ids: np.ndarray, geomgroup: Sequence[int],
              ray_max: float) -> jax.Array:
  """Distances along each site's z axis to the first geom of `geomgroup`.

  The rangefinder convention of MuJoCo: the ray starts at the site's origin `site_xpos` and
  points along the third column of `site_xmat`. A ray that hits nothing, or hits beyond
  `ray_max`, reads `ray_max`.

  Args:
    m: the MJX model.
    d: the MJX data, with kinematics computed.
    site_ids: (n,) ids of the ray-caster sites, in reading order.
    geomgroup: 6-entry mask of the geom groups the rays see.
    ray_max: range of the rays, metres.

  Returns:
    (n,) distances in metres, in [0, ray_max].
  """
  pnt = d.site_xpos[site_ids]
  vec = d.site_xmat[site_ids][:, :, 2]
  dist, _ = jax.vmap(lambda p, v: mjx.ray(m, d, p, v, tuple(geomgroup)))(pnt, vec)
  return jnp.where(dist < 0.0, ray_max, jnp.minimum(dist, ray_max))
