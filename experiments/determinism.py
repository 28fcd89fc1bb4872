"""Does one config train alike in two processes?

    python -m experiments.determinism [--root DIR] [--out FILE.json] -- <hrljax.train flags>

trains the config of the flags twice, each time in a fresh `python -m hrljax.train` process
(`ROOT/a`, `ROOT/b`), then compares the two runs: every leaf of their newest checkpoints
(parameters, normalisers, optimiser states, the key) and every scalar of every metrics record
both have (timings left out). On a CPU the two are bitwise equal (`tests/run/test_faults.py`
compares a run faulted in five processes with one trained in the test's); on a GPU the report
gives the largest absolute and relative differences: the tolerance to state.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from hrljax.run import checkpoint, configio, metrics, rundir
from hrljax.run.errors import ArgumentParser, UserError, cli

TIMING_KEYS = ("seconds", "steps_per_sec", "population_steps_per_sec")
"""Scalars of a train record that measure time, not training."""
WINDOW_KEYS = ("episodes", "episode_return", "success")
"""Scalars of a train record over the episodes since the last evaluation: they follow the
evaluation schedule (a run resumed with another `eval_every` has other windows)."""
SCHEDULE_KEYS = TIMING_KEYS + WINDOW_KEYS
RECORD_KEYS = ("kind", "update", "env_steps", "member")


def _leaves(run_dir: str) -> dict[str, np.ndarray]:
  """Every leaf of the run's newest checkpoint, by its path."""
  return checkpoint.leaves(os.path.join(run_dir, rundir.CHECKPOINT_DIR))


def _gaps(a: np.ndarray, b: np.ndarray) -> tuple[bool, float, float]:
  """(bitwise equal, max |a - b|, max |a - b| / |b|) of two arrays of one shape (NaNs in the
  same places count as equal; relative gaps where b is 0 use |a - b|)."""
  a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
  same = np.array_equal(a, b, equal_nan=True)
  gap = np.where(np.isnan(a) & np.isnan(b), 0.0, np.abs(a - b))
  gap = np.nan_to_num(gap, nan=np.inf)
  rel = gap / np.where(b == 0, 1.0, np.abs(b))
  return same, float(gap.max(initial=0.0)), float(rel.max(initial=0.0))


def _summary(pairs: list[tuple[str, np.ndarray, np.ndarray]]) -> dict:
  """How many of the (name, a, b) pairs differ, the largest gaps and where."""
  out = {"bitwise": True, "compared": len(pairs), "differing": 0, "max_abs": 0.0,
         "max_rel": 0.0, "worst": None}
  for name, a, b in pairs:
    same, gap, rel = _gaps(a, b)
    if not same:
      out["bitwise"] = False
      out["differing"] += 1
    if gap > out["max_abs"]:
      out["max_abs"], out["worst"] = gap, name
    out["max_rel"] = max(out["max_rel"], rel)
  return out


def _records(run_dir: str) -> dict[tuple, dict]:
  return {(r["kind"], r["update"], metrics.member_of(r)): r for r in metrics.read(run_dir)}


def compare(run_a: str, run_b: str, skip: tuple[str, ...] = TIMING_KEYS) -> dict:
  """The differences between two runs of one config.

  Args:
    run_a: a run directory.
    run_b: another, of the same config.
    skip: train-record scalars not compared (default: the timings; evaluation records are
      compared whole).

  Returns:
    {'params': ..., 'metrics': ...}, each with `bitwise`, `compared` (leaves, or record
    scalars of the records both runs have), `differing`, `max_abs`, `max_rel` and `worst`
    (the leaf path or record field with the largest absolute gap).
  """
  la, lb = _leaves(run_a), _leaves(run_b)
  if {k: x.shape for k, x in la.items()} != {k: x.shape for k, x in lb.items()}:
    raise UserError(f"{run_a} and {run_b} hold checkpoints of different structures")
  params = _summary([(path, la[path], lb[path]) for path in sorted(la)])
  ra, rb = _records(run_a), _records(run_b)
  pairs = [(f"{k[0]} update {k[1]} member {k[2]}: {name}", ra[k][name], rb[k][name])
           for k in sorted(set(ra) & set(rb)) for name in ra[k]
           if name in rb[k] and name not in RECORD_KEYS
           and not (k[0] == "train" and name in skip)]
  return {"params": params, "metrics": _summary(pairs),
          "records_only_in_one": len(set(ra) ^ set(rb))}


def describe(what: str, s: dict) -> str:
  """One line of a comparison's summary."""
  if s["bitwise"]:
    return f"{what}: bitwise equal ({s['compared']} compared)"
  return (f"{what}: {s['differing']} of {s['compared']} differ; max abs {s['max_abs']:.3g} "
          f"({s['worst']}), max rel {s['max_rel']:.3g}")


def main(argv: list[str]) -> int:
  split = argv.index("--") if "--" in argv else len(argv)
  p = ArgumentParser(prog="experiments.determinism", description=__doc__.split("\n\n")[0])
  p.add_argument("--root", default=os.path.join(
      "runs", f"determinism-{time.strftime('%Y%m%d-%H%M%S')}"))
  p.add_argument("--out", default=None,
                 help="where the JSON report goes (default ROOT/report.json)")
  args, flags = p.parse_args(argv[:split]), argv[split + 1:]
  if "--run" in flags:
    raise UserError("give the run's folder as --root (before --), not --run")
  runs = [os.path.join(args.root, name) for name in ("a", "b")]
  for run in runs:
    done = subprocess.run([sys.executable, "-m", "hrljax.train", *flags, "--run", run])
    if done.returncode:
      raise UserError(f"training {run} failed (exit status {done.returncode})")
  report = {"runs": runs, "flags": flags, **compare(*runs)}
  report["device"] = rundir.read_summary(runs[0])["device"]
  out = args.out or os.path.join(args.root, "report.json")
  os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
  configio.write_atomic(out, json.dumps(report, indent=2))
  print(f"{report['device']}: {describe('parameters', report['params'])}")
  print(f"{report['device']}: {describe('metrics', report['metrics'])}")
  print(f"report: {out}")
  return 0


if __name__ == "__main__":
  sys.exit(cli(main))
