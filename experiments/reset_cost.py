"""What the auto-reset costs the env step: (a) the walls physics alone against `env.step` with a
forward-dynamics start (`mjx.forward` for every env at every step, as before the start became
kinematics-only), with the kinematics-only start, and `env.advance` (no auto-reset at all).

    python -m experiments.reset_cost [--body ant] [--num-envs 256] [--steps 20] [--out PREFIX]

The benchmark's own rollouts and timing (`hrljax.bench.rollouts`, `hrljax.bench.timing.measure`:
random actions, `vmap` over envs, `lax.scan` over `steps` env steps, chained calls, the median of
5 after 2 warm-up calls), one process; writes PREFIX.json (default
results/<backend>/reset-cost-<body>). A measurement, not a test: on a CPU the ratios are the
information, absolute speed belongs to `make bench` on a GPU.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys

import jax

from hrljax.bench.rollouts import (Physics, env_step_rollout, first_carry, random_rollout,
                                   walls_physics_rollout)
from hrljax.bench.timing import measure
from hrljax.envs import make_env

REPS = 5


def _median_seconds(fn, state) -> float:
  timing, _ = measure(fn, first_carry(state, 0), REPS)
  return timing.median_s


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser()
  p.add_argument("--body", default="ant")
  p.add_argument("--num-envs", type=int, default=256)
  p.add_argument("--steps", type=int, default=20)
  p.add_argument("--out", default=None)
  args = p.parse_args(argv)
  env = make_env(args.body, arena="full")
  n, t = args.num_envs, args.steps
  reset = jax.jit(jax.vmap(env.reset))
  state = lambda: reset(jax.random.split(jax.random.PRNGKey(0), n))
  s = state()
  seconds = {"a: walls physics": _median_seconds(
      walls_physics_rollout(env, n, t), Physics(data=s.data, layout=s.info.layout))}
  default = env._start_needs_forward
  for label, forward in (("step, forward-dynamics start", True),
                         ("step, kinematics-only start", False)):
    env._start_needs_forward = forward
    seconds[label] = _median_seconds(env_step_rollout(env, n, t), state())
  env._start_needs_forward = default
  advance = functools.partial(random_rollout, jax.vmap(env.advance), n, env.action_size, t)
  seconds["advance (no auto-reset)"] = _median_seconds(advance, state())
  base = seconds["a: walls physics"]
  rows = {k: {"env_steps_per_s": n * t / v, "ratio_to_a": base / v} for k, v in seconds.items()}
  device = jax.devices()[0].device_kind
  for k, r in rows.items():
    print(f"{args.body} {n} envs on {device}: {k:<32} {r['env_steps_per_s']:>12,.0f} env steps/s"
          f"  /(a) {r['ratio_to_a']:.2f}")
  out = args.out or os.path.join("results", jax.default_backend(), f"reset-cost-{args.body}")
  os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
  with open(out + ".json", "w") as f:
    json.dump({"body": args.body, "num_envs": n, "steps": t, "device": device,
               "backend": jax.default_backend(), "rows": rows}, f, indent=2)
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
