"""Whether the corridor env runs on MJX's Warp implementation here, and how close it stays to
MJX-JAX: a table of what works and what fails (docs/warp.md has this machine's).

    python -m experiments.warp_probe [--bodies ball ant] [--num-envs 8] [--steps 20] [--reps 3]

For each body: first the env on `physics='warp'` with `batch_size=num_envs`: `reset`,
`physics_step` and `step` (rays, minimap, auto-reset) under `jit`, `vmap` and `lax.scan`, the
largest differences from the 'jax' env after `steps` control steps of the same random actions
from the same starts, and the median time of each after warm-up (first, so that a call with a
short limit gets the gaps: on a GPU with an empty Warp kernel cache the first compile took 50 s);
then `mjx.step`'s kinematics stages on Warp data, and a Warp data made for one env and vmapped
over 64 (the contact pool is shared). Every stage is caught and reported; the script exits 0.
Needs warp-lang.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
import traceback

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from hrljax.bench.rollouts import env_step_rollout, first_carry, walls_physics_rollout, Physics
from hrljax.bench.timing import measure
from hrljax.envs import make_config
from hrljax.envs.corridor import CorridorEnv
from hrljax.envs.walkers import get_walker


def _first_line(e: BaseException) -> str:
  text = str(e).strip().splitlines()
  return f"{type(e).__name__}: {text[0] if text else ''}"


class Table:
  """Rows of (body, stage, ok, detail), printed as they come."""

  def __init__(self):
    self.rows = []

  def run(self, body: str, stage: str, fn):
    """`fn()`'s result, or None after recording its exception's first line."""
    t = time.perf_counter()
    try:
      out = jax.block_until_ready(fn())
    except Exception as e:  # pylint: disable=broad-except
      self.add(body, stage, False, _first_line(e))
      traceback.print_exc(limit=2, file=sys.stderr)
      return None
    self.add(body, stage, True, f"{time.perf_counter() - t:.1f} s incl. compile")
    return out

  def add(self, body: str, stage: str, ok: bool, detail: str):
    self.rows.append((body, stage, ok, detail))
    print(f"| {body} | {stage} | {'ok' if ok else 'FAILS'} | {detail} |", flush=True)


def _mjx_stages(table: Table, body: str, env: CorridorEnv, num_envs: int):
  """The mjx calls the env makes, one by one, on Warp data vmapped over `num_envs`."""
  m, d0 = env.mjx_model, env.substeps.make_data()
  batch = jax.vmap(lambda _: d0)(jnp.arange(num_envs))
  for name in ("step", "forward", "kinematics", "com_pos", "sensor_pos", "com_vel",
               "sensor_vel"):
    fn = getattr(mjx, name)
    table.run(body, f"mjx.{name}, vmap {num_envs}",
              lambda fn=fn: jax.jit(jax.vmap(fn, in_axes=(None, 0)))(m, batch))


def _shared_pool(table: Table, body: str, env: CorridorEnv, num_envs: int, steps: int):
  """Warp data made for one env, vmapped over `num_envs` on the floor: the worlds share its
  contact pool, so those past it lose their contacts (max |qpos| gap from world 0). Warp's
  overflow warnings, printed from its kernels, are turned off here."""
  m = env.mjx_model.tree_replace({"opt._impl.warn_overflow": 0})
  one = mjx.make_data(env.mj_model, impl="warp")
  batch = jax.vmap(lambda _: one)(jnp.arange(num_envs))
  roll = jax.jit(lambda d: jax.lax.scan(
      lambda d, _: (jax.vmap(mjx.step, in_axes=(None, 0))(m, d), None), d, None,
      length=steps * env.cfg.n_substeps)[0])
  out = table.run(body, f"make_data for 1 env, vmap {num_envs}", lambda: roll(batch))
  if out is not None:
    gap = np.abs(np.asarray(out.qpos) - np.asarray(out.qpos[0])).max(axis=1)
    table.add(body, "  worlds whose qpos leaves world 0's", bool(np.all(gap < 1e-6)),
              f"{int(np.sum(gap >= 1e-6))} of {num_envs} (naconmax {one._impl.naconmax})")  # pylint: disable=protected-access


def _timed(fn, carry, reps: int) -> float:
  """Median seconds of `fn` from a copy of `carry` (`measure` donates it)."""
  timing, _ = measure(fn, jax.tree.map(jnp.copy, carry), reps)
  return timing.median_s


def _env_stages(table: Table, body: str, num_envs: int, steps: int, reps: int):
  """The env on both physics: reset, physics alone, full steps; gaps and times."""
  cfg = make_config("short")
  envs = {p: CorridorEnv(dataclasses.replace(cfg, physics=p), get_walker(body),
                         batch_size=num_envs) for p in ("jax", "warp")}
  keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
  start = {p: table.run(body, f"{p}: jit(vmap(reset)) {num_envs}",
                        lambda e=e: jax.jit(jax.vmap(e.reset))(keys)) for p, e in envs.items()}
  if start["warp"] is None:
    return
  ends, times = {}, {}
  for p, env in envs.items():
    s = start[p]
    phys = jax.jit(walls_physics_rollout(env, num_envs, steps))
    carry = first_carry(Physics(data=s.data, layout=s.info.layout), 0)
    if table.run(body, f"{p}: scan {steps} x vmap physics_step", lambda: phys(carry)) is None:
      continue
    times[f"{p} physics"] = _timed(phys, carry, reps)
    full = jax.jit(env_step_rollout(env, num_envs, steps))
    out = table.run(body, f"{p}: scan {steps} x vmap step (rays, minimap)",
                    lambda: full(first_carry(s, 0)))
    if out is None:
      continue
    ends[p] = out[0].state
    times[f"{p} step"] = _timed(full, first_carry(s, 0), reps)
  if len(ends) == 2:
    a, b = ends["jax"], ends["warp"]
    for name, x, y in (("qpos", a.data.qpos, b.data.qpos), ("qvel", a.data.qvel, b.data.qvel),
                       ("rays", a.obs.rays, b.obs.rays)):
      gap = float(jnp.max(jnp.abs(x - y)))
      table.add(body, f"  max |jax - warp| {name} after {steps} steps", True, f"{gap:.2e}")
  for name, seconds in times.items():
    table.add(body, f"  median {name}, {num_envs} envs x {steps} steps", True,
              f"{seconds * 1e3:.1f} ms ({num_envs * steps / seconds:,.0f} env steps/s)")


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser()
  p.add_argument("--bodies", nargs="+", default=["ball", "ant"])
  p.add_argument("--num-envs", type=int, default=8)
  p.add_argument("--steps", type=int, default=20)
  p.add_argument("--reps", type=int, default=3)
  args = p.parse_args(argv)
  import mujoco  # pylint: disable=g-import-not-at-top
  from importlib.metadata import version  # pylint: disable=g-import-not-at-top
  print(f"mujoco {mujoco.__version__}, mujoco-mjx {version('mujoco-mjx')}, jax {jax.__version__},"
        f" warp-lang {version('warp-lang')}, device {jax.devices()[0]}\n")
  print("| body | stage | result | detail |\n|---|---|---|---|")
  table = Table()
  for body in args.bodies:
    env = CorridorEnv(make_config("short", physics="warp"), get_walker(body),
                      batch_size=args.num_envs)
    _env_stages(table, body, args.num_envs, args.steps, args.reps)
    _mjx_stages(table, body, env, args.num_envs)
    _shared_pool(table, body, env, 64, args.steps)
  failed = sum(not ok for *_, ok, _ in table.rows)
  print(f"\n{len(table.rows) - failed} ok, {failed} failing")
  return 0


if __name__ == "__main__":
  import warp  # pylint: disable=g-import-not-at-top
  warp.config.quiet = True
  sys.exit(main(sys.argv[1:]))
