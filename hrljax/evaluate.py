"""`python -m hrljax.evaluate` (`make evaluate RUN=dir`): a run's agents on layouts of any pool,
fresh ones that no run ever trains or evaluates on included.

    python -m hrljax.evaluate --run RUN [--layouts fresh eval train] [--episodes N] [--out FILE]

Every member of the run's newest checkpoint plays `episodes` greedy episodes (one per env, each
to its end or the time limit) on each named pool, as the training loop's evaluation does:
'train' is the pool training resets drew from, 'eval' the held-out pool the run's learning
curve reports, 'fresh' a third pool of as many layouts as the held-out one, from its own key
stream (`hrljax.envs.arena.SPLITS`). With the run's own `eval_envs` as `episodes`, member i's
'eval' line is the run's last evaluation, exactly (the same keys); the gap between 'eval' and
'fresh' says how much the held-out curve owes to its pool.

Printed per pool and member: success with its 95% Wilson interval, return, x reached, the share
of episodes that ended by a fall, the HL's non-east share and its agreement with the scripted HL
(`rule_agreement`); then the population's mean and range. Written (atomically) to
`RUN/evaluations/update-<u>-episodes-<n>.json`, pools evaluated before at that update and
episode count kept, or to `--out`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import Any

import jax
import numpy as np
import tyro
from scipy import stats

from hrljax.envs.arena import SPLITS
from hrljax.hrl.config import TrainConfig
from hrljax.hrl.population import Population
from hrljax.hrl.trainer import make_train
from hrljax.run import cache, checkpoint
from hrljax.run.errors import UserError, check_writable_dir, cli, parse_flags
from hrljax.run.loop import eval_keys, eval_scalars
from hrljax.run.rundir import load_population

EVALUATIONS_DIR = "evaluations"
"""Folder of a run's evaluations, one JSON file per update and episode count."""
SHOWN = ("return", "x_reached", "fall_share", "non_east_share", "rule_agreement")
"""Scalars printed beside success (every scalar is written)."""


@dataclasses.dataclass(frozen=True)
class EvaluateArgs:
  """Evaluates a run's agents on layout pools.

  Attributes:
    run: the training run's folder.
    layouts: the pools, in the order printed: 'fresh' (never seen in training), 'eval' (the
      run's held-out pool), 'train' (its training pool).
    episodes: greedy episodes per member and pool, one per env. Default: the run's
      `eval_envs`.
    out: the JSON file written. Default: `<run>/evaluations/update-<u>-episodes-<n>.json`.
  """

  run: str
  layouts: tuple[str, ...] = ("fresh", "eval")
  episodes: int | None = None
  out: str | None = None

  def validate(self) -> None:
    """Raises UserError with a one-line message on bad flags; reads only whether the run's
    folder exists."""
    if not os.path.isdir(self.run):
      what = "is a file, not a folder" if os.path.exists(self.run) else "does not exist"
      raise UserError(f"run folder {self.run!r} {what}")
    bad = [s for s in self.layouts if s not in SPLITS]
    if bad or not self.layouts:
      raise UserError(f"unknown layout pool {bad[0] if bad else '(none given)'!r}; valid: "
                      f"{', '.join(SPLITS)}")
    if self.episodes is not None and self.episodes < 1:
      raise UserError(f"episodes must be at least 1, got {self.episodes}")
    if self.out is not None and os.path.isdir(self.out):
      raise UserError(f"--out {self.out} is a folder; name a JSON file")


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
  """The 95% Wilson score interval of a success rate of `successes` out of `n` episodes."""
  ci = stats.binomtest(successes, n).proportion_ci(0.95, method="wilson")
  return float(ci.low), float(ci.high)


def evaluate_pool(cfg: TrainConfig, saved: checkpoint.Checkpoint, layouts: str,
                  episodes: int) -> Any:
  """Every member's greedy episodes on one pool, on the training loop's evaluation keys at the
  checkpoint's update.

  Args:
    cfg: the run's config.
    saved: its checkpoint, every leaf (P, ...).
    layouts: one of `SPLITS`.
    episodes: E, envs (one episode each) per member.

  Returns:
    `EvalMetrics` on the host, every field (P, E, ...).
  """
  cfg = dataclasses.replace(cfg, eval_envs=episodes)
  pop = Population(make_train(cfg, eval_layouts=layouts), cfg.population_size)
  hl = saved.hl.params if saved.hl is not None else None
  keys = eval_keys(cfg.member_seeds, int(saved.update))
  return jax.device_get(jax.jit(pop.evaluate_params)(hl, saved.ll.params, keys))


def member_rows(cfg: TrainConfig, ev: Any) -> list[dict[str, Any]]:
  """Each member's scalars (`hrljax.run.loop.eval_scalars`), its seed, its episodes' success
  count and that rate's 95% Wilson interval."""
  rows = []
  for i, seed in enumerate(cfg.member_seeds):
    wins, n = int(np.sum(ev.success[i])), int(ev.success[i].size)
    rows.append({"member": i, "seed": seed, **eval_scalars(ev, i), "successes": wins,
                 "episodes": n, "success_ci95": wilson_interval(wins, n)})
  return rows


def aggregate(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
  """Mean, min and max over members of every scalar all rows have."""
  names = [k for k, v in rows[0].items() if isinstance(v, float) and all(k in r for r in rows)]
  return {how: {k: float(fn([r[k] for r in rows])) for k in names}
          for how, fn in (("mean", np.mean), ("min", np.min), ("max", np.max))}


def report_lines(pool: str, rows: list[dict[str, Any]]) -> list[str]:
  """The printed table of one pool: a line per member, and the population's when several."""
  lines = []
  for r in rows:
    lo, hi = r["success_ci95"]
    rest = "  ".join(f"{k} {r[k]:.2f}" for k in SHOWN if k in r)
    lines.append(f"{pool:>5}  member {r['member']} (seed {r['seed']})  success "
                 f"{100 * r['success']:5.1f}% [{100 * lo:.0f}-{100 * hi:.0f}%] of "
                 f"{r['episodes']}  {rest}")
  if len(rows) > 1:
    agg = aggregate(rows)
    lines.append(f"{pool:>5}  population  success {100 * agg['mean']['success']:5.1f}% "
                 f"(members {100 * agg['min']['success']:.0f}-"
                 f"{100 * agg['max']['success']:.0f}%)  return {agg['mean']['return']:.2f}")
  return lines


def default_out(run_dir: str, update: int, episodes: int) -> str:
  """`<run>/evaluations/update-<u>-episodes-<n>.json`."""
  return os.path.join(run_dir, EVALUATIONS_DIR,
                      f"update-{update:08d}-episodes-{episodes}.json")


def write_json(path: str, record: dict[str, Any]) -> None:
  """Writes `record` to `path` through a temporary file and a rename, so that an interrupted
  write leaves the previous file whole; pools of the previous file not in `record` are kept."""
  old = {}
  if os.path.exists(path):
    with open(path) as f:
      old = json.load(f)
  record = {**record, "pools": {**old.get("pools", {}), **record["pools"]}}
  os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
  tmp = f"{path}.tmp{os.getpid()}"
  with open(tmp, "w") as f:
    json.dump(record, f, indent=1)
  os.replace(tmp, path)


def main(argv: list[str]) -> int:
  args = parse_flags(lambda: tyro.cli(EvaluateArgs, args=argv, prog="hrljax.evaluate",
                                      description=(
      "A run's agents (every population member) on layout pools: fresh layouts no run "
      "trains or evaluates on, the held-out pool, the training pool.")))
  args.validate()
  cfg, saved, _ = load_population(args.run)
  episodes = args.episodes or cfg.eval_envs
  update = int(saved.update)
  out = args.out or default_out(args.run, update, episodes)
  check_writable_dir(os.path.dirname(os.path.abspath(out)), "the output folder")
  cache.enable()
  print(f"[evaluate] {cfg.agent} on {cfg.body}, {args.run} at update {update} "
        f"({update * cfg.steps_per_update:,} env steps), {cfg.population_size} member(s), "
        f"{episodes} episodes per pool", file=sys.stderr, flush=True)
  pools = {}
  for pool in args.layouts:
    rows = member_rows(cfg, evaluate_pool(cfg, saved, pool, episodes))
    pools[pool] = {"members": rows, **(aggregate(rows) if len(rows) > 1 else {})}
    print("\n".join(report_lines(pool, rows)), flush=True)
  write_json(out, {"run": os.path.abspath(args.run), "body": cfg.body, "agent": cfg.agent,
                   "update": update, "env_steps": update * cfg.steps_per_update,
                   "episodes": episodes, "pools": pools})
  print(f"wrote {out}", file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(cli(main))
