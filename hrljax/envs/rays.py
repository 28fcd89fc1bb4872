"""Egocentric ray casting along the ray-caster sites' z axes, against the geoms the rays see.

`make_caster` picks, once per model and in numpy, the geoms a ray of `mj_ray` would test (geom
group in the mask, visible, static allowed, body not excluded); `cast_rays` then tests each ray
against those geoms only, in their local frames. Planes and boxes are the only types supported:
the arena is made of them, and any other seen geom is refused when the caster is built.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

PLANE, BOX = int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_BOX)
"""The geom types the caster supports, as `geom_type` stores them."""
MINVAL = mujoco.mjMINVAL
"""Smallest local direction component MuJoCo treats as nonzero in its ray-plane and ray-box."""


@dataclasses.dataclass(frozen=True, eq=False)
class GeomSet:
  """Geoms of one type the rays test.

  Attributes:
    ids: (k,) geom ids.
    size: (k, 3) `geom_size` of those geoms.
  """

  ids: np.ndarray
  size: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class RayCaster:
  """The static geoms a ray tests, grouped by type. Build it with `make_caster`.

  Attributes:
    planes: planes; a size[0] or size[1] > 0 bounds the plane's rectangle in that axis.
    boxes: boxes, size holding the half extents.
  """

  planes: GeomSet
  boxes: GeomSet


def seen_geoms(m: mujoco.MjModel, geomgroup: Sequence[int], flg_static: bool = True,
               bodyexclude: int = -1) -> np.ndarray:
  """Ids of the geoms `mj_ray` tests with these arguments.

  A geom is tested when its group (clipped to [0, mjNGROUP - 1]) is on in `geomgroup`, it is
  visible (alpha of its material if it has one, else of its rgba, nonzero), it is not welded
  to the world unless `flg_static`, and it is not on body `bodyexclude`.

  Args:
    m: the model.
    geomgroup: mjNGROUP-entry mask of the geom groups the rays see.
    flg_static: whether geoms welded to the world are seen.
    bodyexclude: id of a body whose geoms are not seen, or -1.

  Returns:
    (k,) int32 geom ids, ascending.

  Raises:
    ValueError: if `geomgroup` does not have mjNGROUP entries.
  """
  if len(geomgroup) != mujoco.mjNGROUP:
    raise ValueError(f"geomgroup needs {mujoco.mjNGROUP} entries, got {len(geomgroup)}")
  group = np.clip(m.geom_group, 0, mujoco.mjNGROUP - 1)
  alpha = m.geom_rgba[:, 3].copy()
  has_mat = m.geom_matid >= 0
  alpha[has_mat] = m.mat_rgba[m.geom_matid[has_mat], 3]
  seen = np.asarray(geomgroup, bool)[group] & (alpha != 0)
  seen &= m.geom_bodyid != bodyexclude
  if not flg_static:
    seen &= m.body_weldid[m.geom_bodyid] != 0
  return np.flatnonzero(seen).astype(np.int32)


def _geom_set(m: mujoco.MjModel, ids: np.ndarray) -> GeomSet:
  """The geoms `ids` of `m` with their sizes."""
  return GeomSet(ids=ids, size=m.geom_size[ids].copy())


def make_caster(m: mujoco.MjModel, geomgroup: Sequence[int], flg_static: bool = True,
                bodyexclude: int = -1) -> RayCaster:
  """The caster of the geoms `seen_geoms` selects (see there for the arguments).

  Raises:
    ValueError: if a selected geom is neither a plane nor a box, naming it, or on a
      `geomgroup` without mjNGROUP entries.
  """
  ids = seen_geoms(m, geomgroup, flg_static, bodyexclude)
  for i in ids:
    if m.geom_type[i] not in (PLANE, BOX):
      name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(i)) or f"#{i}"
      raise ValueError(f"the rays see geom {name!r} of type "
                       f"{mujoco.mjtGeom(m.geom_type[i]).name}; the ray caster supports "
                       "planes and boxes only")
  types = m.geom_type[ids]
  return RayCaster(planes=_geom_set(m, ids[types == PLANE]),
                   boxes=_geom_set(m, ids[types == BOX]))


def plane_hit(size: jax.Array, pnt: jax.Array, vec: jax.Array) -> jax.Array:
  """Distance along a ray, in the plane's frame, to the plane's front face; inf on a miss.

  As MuJoCo's ray-plane: the ray must point against the normal (local z) by more than MINVAL,
  and the hit must lie ahead and inside the rectangle |x| <= size[0], |y| <= size[1], an axis
  of nonpositive size being unbounded.

  Args:
    size: (3,) plane size.
    pnt: (3,) ray origin in the plane's frame.
    vec: (3,) ray direction in the plane's frame.

  Returns:
    () distance in units of |vec|.
  """
  facing = vec[2] <= -MINVAL
  x = -pnt[2] / jnp.where(facing, vec[2], -1.0)
  p = pnt[:2] + x * vec[:2]
  inside = jnp.all((size[:2] <= 0) | (jnp.abs(p) <= size[:2]))
  return jnp.where(facing & (x >= 0) & inside, x, jnp.inf)


def box_hit(size: jax.Array, pnt: jax.Array, vec: jax.Array) -> jax.Array:
  """Distance along a ray, in the box's frame, to the first face it crosses; inf on a miss.

  As MuJoCo's ray-box: the nearest hit of the six faces (see `_box_face_hit`). From inside the
  box, this is the distance to the exit face. Arguments and result as `plane_hit`'s, in the
  box's frame, with `size` the (3,) half extents.
  """
  return jnp.min(jnp.stack([_box_face_hit(size, pnt, vec, axis, side)
                            for axis in range(3) for side in (-1.0, 1.0)]))


def _box_face_hit(size: jax.Array, pnt: jax.Array, vec: jax.Array, axis: int,
                  side: float) -> jax.Array:
  """() distance to the face at `side * size[axis]` of `box_hit`'s box; inf unless the ray
  moves by more than MINVAL along `axis` and cuts the face's rectangle at x >= 0.

  Unrolled face by face in Python: on XLA:CPU this runs ~15 % faster than the same test on
  (2, 3, 3) arrays of sides, faces and coordinates.
  """
  u, w = (axis + 1) % 3, (axis + 2) % 3
  moving = jnp.abs(vec[axis]) > MINVAL
  x = (side * size[axis] - pnt[axis]) / jnp.where(moving, vec[axis], 1.0)
  on_face = (jnp.abs(pnt[u] + x * vec[u]) <= size[u]) & (jnp.abs(pnt[w] + x * vec[w]) <= size[w])
  return jnp.where(moving & (x >= 0) & on_face, x, jnp.inf)


def _set_hits(geoms: GeomSet, hit: Callable, d: mjx.Data, pnt: jax.Array,
              vec: jax.Array) -> jax.Array:
  """(k,) distances from `hit` of one ray to each geom of `geoms`, in that geom's frame."""
  xmat = d.geom_xmat[geoms.ids]
  local_pnt = jnp.einsum("kij,ki->kj", xmat, pnt - d.geom_xpos[geoms.ids])
  local_vec = jnp.einsum("kij,i->kj", xmat, vec)
  size = jnp.asarray(geoms.size, local_pnt.dtype)
  return jax.vmap(hit)(size, local_pnt, local_vec)


def ray_distance(caster: RayCaster, d: mjx.Data, pnt: jax.Array, vec: jax.Array) -> jax.Array:
  """Distance from `pnt` along `vec` to the nearest geom of `caster`, as `mj_ray`.

  Args:
    caster: the geoms to test.
    d: the MJX data of one env, with geom_xpos and geom_xmat computed.
    pnt: (3,) ray origin in world coordinates.
    vec: (3,) ray direction in world coordinates.

  Returns:
    () distance in units of |vec|, inf if the ray hits nothing.
  """
  dists = [_set_hits(geoms, hit, d, pnt, vec)
           for geoms, hit in ((caster.planes, plane_hit), (caster.boxes, box_hit))
           if geoms.ids.size]
  if not dists:
    return jnp.array(jnp.inf, pnt.dtype)
  return jnp.min(jnp.concatenate(dists))


def cast_rays(caster: RayCaster, d: mjx.Data, site_ids: np.ndarray,
              ray_max: float) -> jax.Array:
  """Distances along each site's z axis to the first geom of `caster`.

  The rangefinder convention of MuJoCo: the ray starts at the site's origin `site_xpos` and
  points along the third column of `site_xmat`. A ray that hits nothing, or hits beyond
  `ray_max`, reads `ray_max`.

  Args:
    caster: the geoms the rays see, from `make_caster`.
    d: the MJX data of one env, with kinematics computed.
    site_ids: (n,) ids of the ray-caster sites, in reading order.
    ray_max: range of the rays, metres.

  Returns:
    (n,) distances in metres, in [0, ray_max].
  """
  pnt = d.site_xpos[site_ids]
  vec = d.site_xmat[site_ids][:, :, 2]
  dist = jax.vmap(lambda p, v: ray_distance(caster, d, p, v))(pnt, vec)
  return jnp.minimum(dist, ray_max)
