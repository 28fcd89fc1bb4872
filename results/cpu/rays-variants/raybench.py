import time, jax, jax.numpy as jnp, numpy as np
from hrljax.envs import make_config, make_env
from hrljax.envs import rays
env = make_env("ball", layouts="train", config=make_config("full"))
B = 2048
keys = jax.random.split(jax.random.PRNGKey(0), B)
st = jax.jit(jax.vmap(env.reset))(keys)
d = st.data
caster, sites, rmax = env._ray_caster, env._ray_sites, env.cfg.ray_max
f = jax.jit(jax.vmap(lambda dd: rays.cast_rays(caster, dd, sites, rmax)))
out = f(d).block_until_ready()
hlo = f.lower(d).compile().as_text()
print("dots in HLO:", hlo.count(" dot("), "fusions:", hlo.count("fusion("))
ts=[]
for _ in range(5):
    t=time.perf_counter(); f(d).block_until_ready(); ts.append(time.perf_counter()-t)
print("median ms", 1e3*np.median(ts))

def set_hits_ew(geoms, hit, d, pnt, vec):
  xmat = d.geom_xmat[geoms.ids]
  rel = pnt - d.geom_xpos[geoms.ids]
  local_pnt = jnp.sum(xmat * rel[:, :, None], axis=1)
  local_vec = jnp.sum(xmat * vec[None, :, None], axis=1)
  size = jnp.asarray(geoms.size, local_pnt.dtype)
  return jax.vmap(hit)(size, local_pnt, local_vec)
rays._set_hits = set_hits_ew
f = jax.jit(jax.vmap(lambda dd: rays.cast_rays(caster, dd, sites, rmax)))
out2 = f(d).block_until_ready()
print("ew max diff", float(jnp.max(jnp.abs(out2 - out))), "dots", f.lower(d).compile().as_text().count(" dot("))
ts=[]
for _ in range(5):
    t=time.perf_counter(); f(d).block_until_ready(); ts.append(time.perf_counter()-t)
print("ew median ms", 1e3*np.median(ts))

def cast_shared(caster, d, site_ids, ray_max):
  pnt = d.site_xpos[site_ids[0]]
  vec = d.site_xmat[site_ids][:, :, 2]   # (n,3)
  outs = []
  for geoms, hit in ((caster.planes, rays.plane_hit), (caster.boxes, rays.box_hit)):
    if not geoms.ids.size: continue
    xmat = d.geom_xmat[geoms.ids]
    lp = jnp.sum(xmat * (pnt - d.geom_xpos[geoms.ids])[:, :, None], axis=1)  # (k,3)
    lv = jnp.sum(xmat[None] * vec[:, None, :, None], axis=2)  # (n,k,3)
    size = jnp.asarray(geoms.size, lp.dtype)
    outs.append(jax.vmap(lambda v: jax.vmap(hit)(size, lp, v))(lv))
  return jnp.minimum(jnp.min(jnp.concatenate(outs, axis=1), axis=1), ray_max)
f = jax.jit(jax.vmap(lambda dd: cast_shared(caster, dd, sites, rmax)))
out3 = f(d).block_until_ready()
print("shared max diff", float(jnp.max(jnp.abs(out3 - out))))
ts=[]
for _ in range(5):
    t=time.perf_counter(); f(d).block_until_ready(); ts.append(time.perf_counter()-t)
print("shared median ms", 1e3*np.median(ts))
