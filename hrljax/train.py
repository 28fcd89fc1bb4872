"""`python -m hrljax.train` (`make train`): trains an agent in a run directory.

Every `TrainConfig` field is a flag (`--help` lists them with their defaults). `--arena`
picks the arena preset the env starts from; with no flags at all the defaults fit the machine:
a short-arena run of a few minutes on a CPU, a full-size run on a GPU. A hierarchical agent on a
body that cannot fall (ball, damaged ball) takes the settings of `SOFT_HRL` instead of the
dataclass defaults, each unless its flag is given.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Annotated

import jax
import tyro

from hrljax.envs import ARENAS, ArenaName, get_walker, make_config
from hrljax.hrl.config import TrainConfig
from hrljax.run import cache, configio, devices, loop, rundir
from hrljax.run.devices import SHARD_ENVS, Shard
from hrljax.run.errors import ArgumentParser, UserError, cli, parse_flags


@dataclasses.dataclass(frozen=True)
class TrainArgs:
  """Train an agent on the walls corridor.

  A hierarchical agent on a body that cannot fall (ball, damaged-ball) takes 1 s subgoals (--k
  20 --blocks-per-rollout 2), --guide-form progress, --ll-discount-mode block
  --ll-boundary-discount 0.5 and --hl.entropy-cost 0.05 --hl.entropy-cost-final 0.001 instead
  of the defaults listed, each unless its flag is given (`hrljax.train.SOFT_HRL`).

  Attributes:
    config: the run's configuration.
    run: run directory (default runs/<agent>-<body>-<timestamp>); an existing run of the same
      config resumes (only --total-steps may change), one of another config is refused.
    arena: the arena preset the env config starts from (default: short on a CPU, full on a
      GPU); --env.arena.* flags change single fields of it.
    time_budget_s: stop after about this many seconds, evaluated and checkpointed, so that a
      later call with the same RUN resumes (for command time limits).
    devices: devices per process to train on (default: every local one); with several, the
      envs (or the members, --shard members) are split over them (`hrljax.run.devices`). Not a
      config field: it changes no result beyond XLA's reduction order, so a run resumes on
      any number of devices.
    shard: what several devices split: each member's envs, or whole members (the population
      size a multiple of the device count).
  """

  config: Annotated[TrainConfig, tyro.conf.arg(name="")]
  run: str | None = None
  arena: ArenaName | None = None
  time_budget_s: float | None = None
  devices: int | None = None
  shard: Shard = SHARD_ENVS


def on_gpu() -> bool:
  """Whether JAX's default backend is an accelerator."""
  return jax.default_backend() != "cpu"


def machine_defaults(arena: str | None, gpu: bool | None = None) -> TrainConfig:
  """The embedded default run for this machine (or, with `gpu`, for a GPU or a CPU one):
  short-arena ball for a few minutes on a CPU (1M env steps: the ball's soft settings passed 50%
  held-out success at 563k-973k on 8 of 9 seeds there), a full-size run on a GPU."""
  if on_gpu() if gpu is None else gpu:
    return TrainConfig(env=make_config(arena or "full"), num_envs=2048,
                       total_steps=100_000_000, hl_warmup_steps=5_000_000, eval_every=25,
                       eval_envs=256, checkpoint_every=50)
  return TrainConfig(env=make_config(arena or "short"), num_envs=64, total_steps=1_000_000,
                     hl_warmup_steps=200_000, eval_every=20, eval_envs=16,
                     checkpoint_every=20)


def preparse_arena(argv: list[str]) -> str | None:
  """The value of `--arena` in `argv`, read before the full parse (it sets defaults)."""
  p = ArgumentParser(add_help=False, prog="hrljax.train")
  p.add_argument("--arena", default=None)
  known, _ = p.parse_known_args(argv)
  if known.arena is not None and known.arena not in ARENAS:
    raise UserError(f"unknown arena {known.arena!r}; valid arenas: {', '.join(ARENAS)}")
  return known.arena


SOFT_HRL = ((("--k",), "k", 20), (("--blocks-per-rollout",), "blocks_per_rollout", 2),
            (("--guide-form",), "guide_form", "progress"),
            (("--ll-discount-mode",), "ll_discount_mode", "block"),
            (("--ll-boundary-discount", "--ll-discount-mode"), "ll_boundary_discount", 0.5),
            (("--hl.entropy-cost",), "hl.entropy_cost", 0.05),
            (("--hl.entropy-cost-final", "--hl.entropy-cost"), "hl.entropy_cost_final", 0.001))
"""(flags, field, value): a hierarchical agent's settings on a body that cannot fall (ball,
damaged ball), each unless one of its flags is given: 1 s subgoals (20 LL steps, the rollout
kept at 40), the LL's discount halved across a subgoal boundary, its guiding reward paid per
step's progress, and the HL's entropy bonus falling from 0.05 to 0.001 (the "soft" settings of
docs/design.md). On the GPU's full arena, seeds 0-4, these ball sources passed 90% held-out
success on 4 of 5 by 16.4M env steps, where the constant-discount settings (the dataclass
defaults, which the ant keeps) passed 50% on none of 5 in 12M and on 2 of 3 in 24M; and only
these sources' HLs have helped the ant: frozen over a fresh ant LL they beat the ant from
scratch on 2 of 5 seeds, finetuned on 3 of 5 (results/ball-to-ant-5-seeds-gpu-2026-12-24,
results/fig4-damaged-ball-gpu-h200-2026-12-24). A `--k` given alone keeps 2 blocks a rollout."""


def flags_text(pairs) -> str:
  """(flag, value) pairs as a command line's words: '--ll-fall-reward -1 --k 10 ...'."""
  return " ".join(f"{flag} {value:g}" if isinstance(value, float) else f"{flag} {value}"
                  for flag, value in pairs)


def given(argv: list[str], flag: str) -> bool:
  """Whether `flag` (e.g. '--hl.entropy-cost') is on the command line, as '--a-b', '--a_b' or
  with '=value'."""
  norm = lambda a: a.split("=")[0].replace("_", "-")
  return any(norm(a) == flag for a in argv if a.startswith("--"))


def _replaced(cfg, field: str, value):
  """`cfg` with the dotted `field` ('hl.entropy_cost') set to `value`."""
  head, _, rest = field.partition(".")
  inner = _replaced(getattr(cfg, head), rest, value) if rest else value
  return dataclasses.replace(cfg, **{head: inner})


def body_defaults(cfg: TrainConfig, argv: list[str]) -> TrainConfig:
  """`cfg` with `SOFT_HRL`'s settings where they apply: a hierarchical agent on a body that
  cannot fall, each setting unless one of its flags is in `argv`."""
  if not cfg.agent_spec.hierarchical or get_walker(cfg.body).can_fall:
    return cfg
  for flags, field, value in SOFT_HRL:
    if not any(given(argv, f) for f in flags):
      cfg = _replaced(cfg, field, value)
  return cfg


def parse_train(argv: list[str], gpu: bool | None = None) -> TrainArgs:
  """`hrljax.train`'s command line as it trains: `parse` over this machine's defaults (or a
  GPU's or a CPU's, with `gpu`) for `--arena`, then the body's (`body_defaults`)."""
  args = parse(argv, machine_defaults(preparse_arena(argv), gpu))
  return dataclasses.replace(args, config=body_defaults(args.config, argv))


def parse(argv: list[str], defaults: TrainConfig, prog: str = "hrljax.train") -> TrainArgs:
  """Parses `argv` into `TrainArgs` on top of `defaults` (tyro; `--help` exits here).

  `--seeds A B ...` makes a population (its first seed is also written as `seed`); `--seed N`
  alone makes the population of one, even over defaults that held a population.

  Raises:
    UserError: on an unknown flag or a bad value, with tyro's message in one line.
  """
  args = parse_flags(lambda: tyro.cli(TrainArgs, args=argv, prog=prog,
                                      default=TrainArgs(config=defaults)))
  flags = {a.split("=")[0] for a in argv}
  cfg = args.config
  if "--seeds" in flags and cfg.seeds:
    cfg = dataclasses.replace(cfg, seed=cfg.seeds[0])
  elif "--seed" in flags:
    cfg = dataclasses.replace(cfg, seeds=())
  return dataclasses.replace(args, config=cfg)


def check_earlier_defaults(run_dir: str, cfg: TrainConfig) -> None:
  """Refuses, with the flags that resume it, a run in `run_dir` that differs from `cfg` only in
  settings `SOFT_HRL` gives (a ball run from before they were its defaults, resumed without
  flags); any other difference is left to `rundir.check_run_dir`.

  Raises:
    UserError: naming the run's own values of those settings as flags.
  """
  if not os.path.isfile(os.path.join(run_dir, rundir.CONFIG_FILE)):
    return
  old = rundir.load_config(run_dir)
  diff = configio.differences(old, cfg, ignore=rundir.RESUMABLE_CHANGES)
  soft = {field: flags[0] for flags, field, _ in SOFT_HRL}
  if not diff or not set(diff) <= set(soft):
    return
  flags = flags_text((soft[f], configio.field(old, f)) for f in soft if f in diff)
  raise UserError(f"{run_dir} holds a run with other {', '.join(diff)} (a ball's settings "
                  f"before 2026-12-24, when hrljax.train.SOFT_HRL became its defaults?): give "
                  f"its own, {flags} (make train ARGS=\"...\"), to resume it, or a new RUN=")


def main(argv: list[str]) -> int:
  devices.initialize()
  cache.enable()
  args = parse_train(argv)
  cfg = args.config
  if args.run is not None:
    check_earlier_defaults(args.run, cfg)
  cfg.validate()  # before the placement reads its sizes
  placement = devices.placement(args.devices, cfg.num_envs, cfg.population_size, args.shard)
  if args.run is None and jax.process_count() > 1:
    raise UserError(f"a run of {jax.process_count()} processes needs --run (RUN=): the same "
                    f"directory, on a file system every host shares, in every process")
  summary = loop.train(cfg, args.run or rundir.default_run_dir(cfg),
                       time_budget_s=args.time_budget_s, placement=placement)
  return 0 if summary else 1


if __name__ == "__main__":
  sys.exit(cli(main))
