"""Fixtures of the run-machinery tests: one tiny config and one tiny trained source run."""

import dataclasses

import pytest

from hrljax.envs import make_config
from hrljax.hrl.config import PPOConfig, TrainConfig
from hrljax.run import loop


TINY_TIMESTEP = 0.05
"""One physics step per env step (`EnvConfig.timestep` = `control_dt`): the tiny runs test the
run machinery, not the physics (`tests/envs` does), and without the substep loop XLA compiles
about a third less (a tiny CPU run's compile 51 s instead of 75 s)."""


def tiny_config(**overrides) -> TrainConfig:
  """Ball on the short arena, one physics step per env step, 8 envs, k=5, 2 blocks a rollout
  (80 env steps an update), with the ball's other settings of `hrljax.train.SOFT_HRL` (what
  `hrljax.train` gives a ball from `TINY_FLAGS`)."""
  cfg = TrainConfig(body="ball", env=make_config("short", time_limit=40, timestep=TINY_TIMESTEP),
                    num_envs=8, k=5, blocks_per_rollout=2, total_steps=160, eval_every=1,
                    eval_envs=2, checkpoint_every=1, guide_form="progress",
                    ll_discount_mode="block", ll_boundary_discount=0.5,
                    hl=PPOConfig(discount=0.97, entropy_cost=0.05, entropy_cost_final=0.001,
                                 num_minibatches=2, update_epochs=2),
                    ll=PPOConfig(num_minibatches=2, update_epochs=2))
  return dataclasses.replace(cfg, **overrides)


TINY_FLAGS = {"arena": "short", "env.time-limit": "40", "env.timestep": str(TINY_TIMESTEP),
              "num-envs": "8", "k": "5", "blocks-per-rollout": "2", "hl-warmup-steps": "0",
              "total-steps": "160", "eval-every": "1", "eval-envs": "2", "checkpoint-every": "1",
              "hl.num-minibatches": "2", "hl.update-epochs": "2", "ll.num-minibatches": "2",
              "ll.update-epochs": "2"}
"""`tiny_config` as `hrljax.train` flags (over the CPU machine defaults), by name."""


def tiny_flags(**overrides: str) -> list[str]:
  """`TINY_FLAGS` as an argv, with `overrides` (names with '_' for '-': `total_steps="560"`)."""
  flags = {**TINY_FLAGS, **{k.replace("_", "-"): v for k, v in overrides.items()}}
  return [a for name, value in flags.items() for a in (f"--{name}", value)]


REFERENCE_UPDATES = 5


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory) -> str:
  """An uninterrupted five-update HRL run of ball (`tiny_config`), in this process: what the
  runs interrupted by faults must end as, bitwise (it keeps checkpoints 3, 4 and 5)."""
  run_dir = str(tmp_path_factory.mktemp("runs") / "hrl-ball-reference")
  loop.train(tiny_config(total_steps=REFERENCE_UPDATES * 80), run_dir, log=lambda *_: None)
  return run_dir


@pytest.fixture(scope="session")
def source_run(tmp_path_factory) -> str:
  """A finished two-update HRL run of ball, the source of the transfer tests."""
  run_dir = str(tmp_path_factory.mktemp("runs") / "hrl-ball-source")
  loop.train(tiny_config(), run_dir, log=lambda *_: None)
  return run_dir


POPULATION_SEEDS = (0, 3)


@pytest.fixture(scope="session")
def population_source(tmp_path_factory) -> str:
  """A finished two-update HRL population run of ball, seeds 0 and 3."""
  run_dir = str(tmp_path_factory.mktemp("runs") / "hrl-ball-population")
  loop.train(tiny_config(seeds=POPULATION_SEEDS), run_dir, log=lambda *_: None)
  return run_dir
