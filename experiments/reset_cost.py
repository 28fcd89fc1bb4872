"""What the auto-reset costs the env step: (a) the walls physics alone against `env.step` with a
forward-dynamics start (`mjx.forward` for every env at every step, as before the start became
kinematics-only), with the kinematics-only start, and `env.advance` (no auto-reset at all).

    python -m experiments.reset_cost [--body ant] [--num-envs 256] [--steps 20] [--out PREFIX]

One process, jitted `lax.scan` of `steps` env steps over `jax.vmap`, uniform random actions,
the median of 3 timed calls after 2 warm-up calls; writes PREFIX.json (default
results/<backend>/reset-cost-<body>). A measurement, not a test: on a CPU the ratios are the
information, absolute speed belongs to `make bench` on a GPU.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax

from hrljax.envs import make_env


def _median_seconds(f, *args) -> float:
  for _ in range(2):
    jax.block_until_ready(f(*args))
  times = []
  for _ in range(3):
    t = time.perf_counter()
    jax.block_until_ready(f(*args))
    times.append(time.perf_counter() - t)
  return sorted(times)[1]


def _scan(step):
  """jit of a `lax.scan` of the batched `step` over the leading axis of the actions."""
  return jax.jit(lambda s, a: jax.lax.scan(lambda s, x: (step(s, x), None), s, a)[0])


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser()
  p.add_argument("--body", default="ant")
  p.add_argument("--num-envs", type=int, default=256)
  p.add_argument("--steps", type=int, default=20)
  p.add_argument("--out", default=None)
  args = p.parse_args(argv)
  env = make_env(args.body, arena="full")
  n, t = args.num_envs, args.steps
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
  actions = jax.random.uniform(jax.random.PRNGKey(1), (t, n, env.action_size), minval=-1.0,
                               maxval=1.0)
  physics = jax.vmap(lambda s, a: s.replace(data=env.physics_step(s.data, a, s.info.layout)))
  seconds = {"a: walls physics": _median_seconds(_scan(physics), state, actions)}
  default = env._start_needs_forward
  for label, forward in (("step, forward-dynamics start", True),
                         ("step, kinematics-only start", False)):
    env._start_needs_forward = forward
    seconds[label] = _median_seconds(_scan(jax.vmap(env.step)), state, actions)
  env._start_needs_forward = default
  seconds["advance (no auto-reset)"] = _median_seconds(_scan(jax.vmap(env.advance)), state,
                                                        actions)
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
