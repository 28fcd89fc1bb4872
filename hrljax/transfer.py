"""`python -m hrljax.transfer` (`make transfer SRC=ball DST=ant`): moves a trained HL to
another body and trains that body's LL from guiding rewards only.

The HL (parameters and observation normaliser) comes from SRC's newest run under `runs/` (or
from `--ckpt <run dir>`, or from an archive of one run, `--ckpt <file>.tgz`) and stays frozen
(`--hl frozen`, default) or is finetuned (`--hl finetune`). The LL starts fresh (`--ll fresh`,
default; the only choice when the two bodies' LL observation or action sizes differ) or from
SRC's LL (`--ll finetune`). With `--agent flat` a flat baseline run is finetuned (or retrained)
on DST instead. Every other `TrainConfig` field is a flag, defaulting to the source run's value
(but a fresh LL on a body that can fall, from a source whose body cannot, as in ball -> ant,
takes the discount, guiding reward and fall reward of `FALLING_LL`); the arena, control step
and HL inputs must match the source.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing

import jax

from hrljax.envs import BODIES, get_walker
from hrljax.hrl.config import AGENTS, TrainConfig
from hrljax.hrl import population
from hrljax.run import cache, configio, loop, rundir
from hrljax.run.errors import ArgumentParser, UserError, cli
from hrljax.run.source import HLMode, LLMode, Source
from hrljax.train import flags_text, given, parse

HL_MODES: tuple[str, ...] = typing.get_args(HLMode)
LL_MODES: tuple[str, ...] = typing.get_args(LLMode)

FALLING_LL = (("--ll-discount-mode", "ll_discount_mode", "constant"),
              ("--ll-boundary-discount", "ll_boundary_discount", 0.0),
              ("--guide-form", "guide_form", "average"),
              ("--ll-fall-reward", "ll_fall_reward", -1.0))
"""(flag, field, value): what a fresh LL takes, each unless its flag is given, when the new body
can fall and the source's cannot (ball -> ant): the discount over the whole episode and Eq. (1)'s
guiding reward (the default LL's), and -1 on a fall (about eight blocks' guiding reward at
0.5 m/s). With them the soft ball source's frozen HL took a fresh ant LL to 50% held-out success
on 2 of 3 seeds where the ant from scratch never got there in 80M env steps
(results/ball-to-ant-gpu-h100-2026-12-23); with the source's block discount the ant LLs leapt
and flipped (results/transfer-ant-ll-gpu-h200-2026-12-22)."""


MUST_MATCH = ("env", "k", "net.conv_features", "net.conv_patches", "net.hl_hidden")
"""Fields a transferred HL needs unchanged: the arena, control step and every env setting
(the HL's inputs and the task), the subgoal period, and the HL network's shape."""


def incompatible(src: TrainConfig, dst: TrainConfig) -> list[str]:
  """The `MUST_MATCH` fields (dotted, down to single env fields) that differ."""
  out = []
  for name in MUST_MATCH:
    a, b = configio.field(src, name), configio.field(dst, name)
    if dataclasses.is_dataclass(a):
      out += [f"{name}.{d}" for d in configio.differences(a, b)]
    elif a != b:
      out.append(name)
  return out


def _preparse(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
  p = ArgumentParser(add_help=False, prog="hrljax.transfer")
  p.add_argument("--src")
  p.add_argument("--dst")
  p.add_argument("--ckpt")
  p.add_argument("--hl", default="frozen")
  p.add_argument("--ll", default=None)
  p.add_argument("--src-member", type=int, default=None)
  return p.parse_known_args(argv)


HELP = """usage: hrljax.transfer --src BODY --dst BODY [--ckpt RUN_DIR|ARCHIVE]
                       [--hl frozen|finetune] [--ll fresh|finetune] [any hrljax.train flag]

Transfers the HL trained on SRC to DST and trains DST's LL from guiding rewards only.
  --src BODY         source body; its newest run under runs/ is used unless --ckpt is given
  --dst BODY         destination body
  --ckpt RUN_DIR     the source run directory, or an archive of one (.tgz: unpacked once
                     into runs/unpacked/<its name>/)
  --hl MODE          frozen (default) or finetune
  --ll MODE          fresh (default for hrl) or finetune (source LL; sizes must match;
                     default for flat agents)
  --src-member J     every member starts from the source's member J (default: member i of
                     the transfer from source member i; the seeds default to the source's)
The remaining flags are those of `python -m hrljax.train --help`; they default to the source
run's values (seed, total steps, num envs, PPO settings ...), except that a fresh LL on a body
that can fall from one that cannot (ball -> ant) takes
""" + flags_text((flag, value) for flag, _, value in FALLING_LL) + "\nunless given."


def _check_body(name: str, what: str) -> None:
  if name is None:
    raise UserError(f"give {what.upper()}=<body> (--{what}); bodies: {', '.join(BODIES)}")
  if name not in BODIES:
    raise UserError(f"unknown {what} body {name!r}; valid bodies: {', '.join(BODIES)}")


def _requested_agent(rest: list[str]) -> str:
  p = ArgumentParser(add_help=False, prog="hrljax.transfer")
  p.add_argument("--agent", default="hrl")
  agent = p.parse_known_args(rest)[0].agent
  if agent not in AGENTS:
    raise UserError(f"unknown agent {agent!r}; valid agents: {', '.join(AGENTS)}")
  return agent


def plan(argv: list[str]):
  """Resolves a transfer request into (src_dir, src_cfg, dst_cfg, hl_mode, ll_mode, run_dir,
  time budget, source member or None).

  Raises:
    UserError: on any bad request, with a one-line message.
  """
  known, rest = _preparse(argv)
  _check_body(known.src, "src")
  _check_body(known.dst, "dst")
  if known.hl not in HL_MODES:
    raise UserError(f"unknown HL mode {known.hl!r}; valid: {', '.join(HL_MODES)}")
  if known.ll is not None and known.ll not in LL_MODES:
    raise UserError(f"unknown LL mode {known.ll!r}; valid: {', '.join(LL_MODES)}")
  agent = _requested_agent(rest)
  if known.ckpt and known.ckpt.endswith(rundir.ARCHIVE_SUFFIXES):
    src_dir = rundir.unpack_run(known.ckpt)
  else:
    src_dir = known.ckpt or rundir.newest_run(known.src, agent)
  src = rundir.load_config(src_dir)
  if src.body != known.src:
    raise UserError(f"{src_dir} is a run of {src.body}, not of SRC={known.src}")
  if src.agent != agent:
    kind = "flat" if not src.hierarchical else "HRL"
    raise UserError(f"{src_dir} is a {kind} run ({src.agent}), not an {agent} source; pass "
                    f"AGENT={src.agent} or another CKPT")
  hierarchical = src.hierarchical
  ll_mode = known.ll or ("fresh" if hierarchical else "finetune")
  defaults = dataclasses.replace(src, body=known.dst, freeze_hl=hierarchical and
                                 known.hl == "frozen", freeze_ll=False)
  if falls_first(src, known.dst, ll_mode):
    defaults = dataclasses.replace(defaults, **{field: v for _, field, v in FALLING_LL})
  args = parse(rest, defaults, prog="hrljax.transfer")
  dst = args.config
  dst.validate()  # before the checks below read its fields
  bad = incompatible(src, dst)
  if bad:
    raise UserError(f"the source run {src_dir} and the transfer differ in {', '.join(bad)}; "
                    f"an HL only transfers between identical arenas, control steps and HL "
                    f"inputs")
  if dst.agent != src.agent:
    raise UserError(f"the transfer's agent {dst.agent} differs from the source's {src.agent}")
  tag = f"from-{known.src}-hl-{known.hl}-ll-{ll_mode}" if hierarchical else f"from-{known.src}"
  run_dir = args.run or rundir.default_run_dir(dst, tag=tag)
  rundir.check_run_dir(run_dir, dst)
  j = known.src_member
  if j is not None and not 0 <= j < src.population_size:
    raise UserError(f"--src-member {j}: the source {src_dir} has members 0-"
                    f"{src.population_size - 1}")
  if j is None and dst.population_size != src.population_size:
    raise UserError(f"the source {src_dir} has {src.population_size} member(s) and the transfer "
                    f"{dst.population_size}: give as many seeds, or --src-member J to start "
                    f"every member from source member J")
  return src_dir, src, dst, known.hl, ll_mode, run_dir, args.time_budget_s, j


def falls_first(src: TrainConfig, dst: str, ll_mode: str) -> bool:
  """Whether a transfer trains a fresh LL on a body `dst` that can fall from a source whose body
  cannot (the case `FALLING_LL` is for)."""
  return (src.hierarchical and ll_mode == "fresh" and get_walker(dst).can_fall
          and not get_walker(src.body).can_fall)


def notes(src: TrainConfig, dst: TrainConfig, ll_mode: str, argv: list[str]) -> list[str]:
  """Lines a transfer prints before it trains.

  When `FALLING_LL` replaced some of the source's LL settings (their flags not on the command
  line), which ones and how to keep the source's; otherwise, when the new body can fall and
  its LL takes the source's block discount (cut at every subgoal) without
  `--ll-discount-mode` on the command line, that such ant LLs learned to leap and flip.
  """
  if falls_first(src, dst.body, ll_mode):
    changed = [(flag, getattr(src, field), value) for flag, field, value in FALLING_LL
               if not given(argv, flag) and getattr(src, field) != value]
    if not changed:
      return []
    now = flags_text((flag, value) for flag, _, value in changed)
    was = flags_text((flag, old) for flag, old, _ in changed)
    return [f"note: the {dst.body} can fall and the {src.body} could not: its fresh LL takes "
            f"{now} (results/ball-to-ant-gpu-h100-2026-12-23); give {was} to keep the "
            f"source's"]
  if (not get_walker(dst.body).can_fall or dst.ll_discount_mode != "block"
      or given(argv, "--ll-discount-mode")):
    return []
  return [f"note: the {dst.body} LL takes the source's block discount (cut at every subgoal); "
          "under it the GPU's ant LLs ended most episodes by leaping or flipping "
          "(results/transfer-ant-ll-gpu-h200-2026-12-22), with --ll-discount-mode constant "
          "--ll-boundary-discount 0 they did not (results/transfer-ant-ll-episode-gpu-h100-"
          "2026-12-23)"]


def source_params(saved_params, src_member: int | None, size: int):
  """The (P, ...) initial parameters of a transfer's members: source member i for member i,
  or source member `src_member` for all."""
  if src_member is None:
    return saved_params
  return population.repeat(population.member(saved_params, src_member), size)


def main(argv: list[str]) -> int:
  if "-h" in argv or "--help" in argv:
    print(HELP)
    return 0
  cache.enable()
  src_dir, src, dst, hl_mode, ll_mode, run_dir, budget, src_member = plan(argv)
  for line in notes(src, dst, ll_mode, argv):
    print(line)
  _, saved, _ = rundir.load_population(src_dir)
  size = dst.population_size
  hl = source_params(saved.hl.params, src_member, size) if saved.hl is not None else None
  ll = None
  if ll_mode == "finetune":
    trainer = loop.compiled(dst).trainer  # the one `loop.train` trains with
    fresh_ll = jax.eval_shape(lambda key: trainer.init_params(key)[1], jax.random.PRNGKey(0))
    sizes = lambda tree: [x.shape for x in jax.tree.leaves(tree)]
    if sizes(fresh_ll) != sizes(population.member(saved.ll.params, 0)):
      raise UserError(f"LL=finetune needs equal LL observation and action sizes; {src.body} and "
                      f"{dst.body} differ: use LL=fresh")
    ll = source_params(saved.ll.params, src_member, size)
  info = Source(source_run=src_dir, source_update=int(saved.update), src=src.body, dst=dst.body,
                hl=hl_mode if src.hierarchical else None, ll=ll_mode,
                source_seeds=src.member_seeds,
                source_members=((src_member,) * size if src_member is not None
                                else tuple(range(size))))
  loop.train(dst, run_dir, hl=hl, ll=ll, source=info, time_budget_s=budget)
  return 0


if __name__ == "__main__":
  sys.exit(cli(main))
