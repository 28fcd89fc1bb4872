"""A/B of how a control step's physics steps are looped, timed in (a) and (b) side by side.

On an H100 (results/bench-h100-2026-12-15/) `Substeps` (the first n-1 physics steps with
sensors disabled in a `fori_loop`, then one with sensors) made the walls physics (a) 9-19%
faster but left the full env step (b), which calls the same `CorridorEnv.physics_step`, where
it was. This times (a) and (b) in one process for three ways of running the n physics steps:

  substeps  `Substeps` as the env uses it: fori_loop of n-1 sensor-free steps, then one step
  unrolled  the same steps with the loop unrolled in Python (no XLA while loop)
  plain     the code before `Substeps`: fori_loop of n steps, sensors in every one

    python -m experiments.substeps_ab [--body ant] [--num-envs 4096] [--steps 100] [--reps 5]
        [--out FILE.json]

Each variant replaces the env's physics-step function (its `substeps` attribute) in a
`hrljax.bench` `Bench`, whose own parts (a) and (b) are then compiled and timed, so they are
exactly the benchmark's; the order is substeps, unrolled, plain, then substeps again, so a
drift of the machine shows as two different substeps rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Callable

import jax
from mujoco import mjx

from hrljax.bench.cli import Bench
from hrljax.bench.config import BenchConfig
from hrljax.envs.substeps import Substeps


def unrolled(sub: Substeps) -> Callable[[mjx.Data], mjx.Data]:
  """`sub`'s physics steps with the sensor-free ones unrolled in Python."""

  def step(d: mjx.Data) -> mjx.Data:
    for _ in range(sub.n - 1):
      d = mjx.step(sub.quiet, d)
    return mjx.step(sub.model, d)

  return step


def plain(sub: Substeps) -> Callable[[mjx.Data], mjx.Data]:
  """`sub.n` plain physics steps, sensors in every one, in a fori_loop."""
  return lambda d: jax.lax.fori_loop(0, sub.n, lambda _, d: mjx.step(sub.model, d), d)


VARIANTS = {"substeps": lambda sub: sub, "unrolled": unrolled, "plain": plain}


def time_variant(bench: Bench, variant: str, num_envs: int) -> dict:
  """env steps/s of `bench`'s parts (a) and (b) with its env's physics steps run as `variant`."""
  env = bench.env
  original = env.substeps
  env.substeps = VARIANTS[variant](original)
  try:
    row = {"variant": variant}
    for part in ("a", "b"):
      r = bench.run(part, num_envs)
      row[part] = r.env_steps_per_s
      row[f"{part}_times_s"] = list(r.timing.times_s)
      row[f"{part}_compile_s"] = r.timing.compile_s
    row["b/a"] = row["b"] / row["a"]
    return row
  finally:
    env.substeps = original


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("--body", default="ant")
  p.add_argument("--num-envs", type=int, default=4096)
  p.add_argument("--steps", type=int, default=100)
  p.add_argument("--reps", type=int, default=5)
  p.add_argument("--arena", default="full")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", default=None)
  args = p.parse_args(argv)
  cfg = BenchConfig(body=args.body, num_envs=(args.num_envs,), parts=("a", "b"),
                    arena=args.arena, steps=args.steps, reps=args.reps, seed=args.seed)
  bench = Bench(cfg.resolved(jax.default_backend()))
  rows = []
  for variant in ("substeps", "unrolled", "plain", "substeps"):
    rows.append(time_variant(bench, variant, args.num_envs))
    r = rows[-1]
    print(f"{variant:9s} (a) {r['a']:12,.0f}  (b) {r['b']:12,.0f}  (b)/(a) {r['b/a']:.2f}  "
          f"compile a {r['a_compile_s']:.1f} s b {r['b_compile_s']:.1f} s", flush=True)
  result = {"device": jax.devices()[0].device_kind, "body": args.body, "num_envs": args.num_envs,
            "steps": args.steps, "reps": args.reps, "arena": args.arena, "rows": rows}
  if args.out:
    with open(args.out, "w") as f:
      json.dump(result, f, indent=1)
  return 0


if __name__ == "__main__":
  sys.exit(main())
