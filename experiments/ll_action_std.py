"""How much action noise a run's LL has left: the pre-tanh standard deviation of its
tanh-Gaussian at fresh episode starts, for each of the 8 subgoals, against a fresh LL's.

    python -m experiments.ll_action_std RUN_DIR [--envs 16]

A diagnostic for finetuning an LL on another body (`make transfer LL=finetune`): an LL whose
noise has shrunk explores little around its old (e.g. inverted) controls.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.hrl.config import N_SUBGOALS
from hrljax.hrl.trainer import make_train
from hrljax.policy import load_policy


def action_std(trainer, ll, obs) -> np.ndarray:
  """(8, action_size) mean pre-tanh std over the batch `obs`, one row per subgoal."""
  low = trainer.actor.low
  net = low._net(low.dist.param_size)
  rows = []
  for g in range(N_SUBGOALS):
    x = jax.vmap(lambda o: low.input(o, jnp.int32(g)))(obs)
    params = net.apply(ll.nets.policy, low.normalize(ll, x))
    rows.append(np.asarray(low.dist.create_dist(params).scale).mean(0))
  return np.stack(rows)


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser()
  p.add_argument("run_dir")
  p.add_argument("--envs", type=int, default=16)
  args = p.parse_args(argv)
  policy = load_policy(args.run_dir)
  trainer = make_train(policy.config)
  keys = jax.random.split(jax.random.PRNGKey(0), args.envs)
  obs = jax.jit(jax.vmap(trainer.env.reset))(keys).obs
  trained = action_std(trainer, policy.ll_params, obs)
  fresh = action_std(trainer, trainer.init_params(jax.random.PRNGKey(0))[1], obs)
  np.set_printoptions(precision=3, suppress=True)
  print(f"{args.run_dir} (update {policy.update}): pre-tanh action std at {args.envs} starts")
  print("trained LL, one row per subgoal (0 = +x, counter-clockwise), one column per actuator:")
  print(trained)
  print(f"trained range {trained.min():.3f}-{trained.max():.3f}; "
        f"fresh LL range {fresh.min():.3f}-{fresh.max():.3f}")
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
