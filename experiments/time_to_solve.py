"""How long from the command to a solved task, compile included, and what the compile cache buys.

    python -m experiments.time_to_solve [--root DIR] [--threshold 0.9] [--limit-s 540]
        [--out FILE.json] -- <hrljax.train flags>

Two fresh `python -m hrljax.train` processes of the flags' config, timed from their launch by
this process's clock, watching the run's metrics file as it grows:

1. **cold**: JAX's persistent compilation cache in an empty `ROOT/cache`. The run goes on until
   an evaluation's held-out success (the members' mean at one update) reaches `--threshold`
   (or `--limit-s` passes, or the run ends), then is stopped with SIGTERM (it checkpoints and
   exits 0). Reported: seconds to the first evaluation record (imports, env build and every
   compile: the training functions are compiled side by side before the first evaluation,
   `hrljax.run.aot`), those compiles' seconds (`compile` of summary.json), the first update's
   seconds, and the seconds and env steps to the solving evaluation.
2. **warm**: the same config in a new run directory, the cache (JAX's and the lowered modules
   of `hrljax.run.aot`) now filled by the cold run; run and stopped the same way. The same
   timings: what a second run of one config pays to start and to solve (on one H200 the ball
   solved in 105.1 s cold and 49.8 s warm: results/time-to-solve-h200-2026-12-24).

The report (`--out`, default `ROOT/report.json`) holds both and the device. Nothing under an
existing ROOT is touched: ROOT must not exist yet.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
from typing import Callable

import numpy as np

from hrljax.run import cache, configio, metrics, rundir
from hrljax.run.errors import ArgumentParser, UserError, cli

POLL_S = 0.2
"""Seconds between two reads of the metrics file (the timings' resolution)."""


def _complete_evals(records: list[dict], size: int) -> dict[int, list[dict]]:
  """{update: its evaluation records} of the updates every one of `size` members evaluated."""
  by_update: dict[int, list[dict]] = {}
  for r in records:
    if r["kind"] == "eval":
      by_update.setdefault(r["update"], []).append(r)
  return {u: evals for u, evals in sorted(by_update.items()) if len(evals) == size}


def solved_at(records: list[dict], threshold: float, size: int) -> dict | None:
  """The first evaluation at which the members' mean held-out success reaches `threshold`.

  Args:
    records: a run's metrics records (`metrics.read`).
    threshold: the success to reach, in [0, 1].
    size: the run's population size: an update counts once every member's evaluation of it is
      recorded.

  Returns:
    {'update', 'env_steps', 'success'} of that evaluation, or None.
  """
  for update, evals in _complete_evals(records, size).items():
    success = float(np.mean([e["success"] for e in evals]))
    if success >= threshold:
      return {"update": update, "env_steps": evals[0]["env_steps"], "success": success}
  return None


def last_success(records: list[dict], size: int) -> float | None:
  """The members' mean held-out success at the newest evaluation all of them recorded."""
  complete = _complete_evals(records, size)
  if not complete:
    return None
  return float(np.mean([e["success"] for e in complete[max(complete)]]))


def watch(command: list[str], run_dir: str, env: dict[str, str], limit_s: float,
          stop_when: Callable[[list[dict]], bool],
          clock: Callable[[], float] = time.perf_counter) -> dict:
  """Runs `command` (a training of `run_dir`), reading its metrics every `POLL_S`, and stops it
  with SIGTERM once `stop_when(records)` holds or `limit_s` have passed.

  Returns:
    {'first_eval_s': seconds from launch to the first evaluation record (None: none came),
     'stopped_s': seconds from launch to `stop_when` holding (None: it never did),
     'records': the metrics records at that moment, 'exit': the process's exit status}.
  """
  start = clock()
  child = subprocess.Popen(command, env=env)
  first_eval = stopped = None
  records: list[dict] = []
  while child.poll() is None:
    time.sleep(POLL_S)
    records = metrics.read(run_dir)
    now = clock() - start
    if first_eval is None and any(r["kind"] == "eval" for r in records):
      first_eval = now
    if stop_when(records):
      stopped = now
      break
    if now > limit_s:
      break
  if child.poll() is None:
    child.send_signal(signal.SIGTERM)
  code = child.wait()
  if stopped is None:
    records = metrics.read(run_dir)
    if first_eval is None and any(r["kind"] == "eval" for r in records):
      first_eval = clock() - start
  return {"first_eval_s": first_eval, "stopped_s": stopped, "records": records, "exit": code}


def measure(root: str, flags: list[str], threshold: float, limit_s: float,
            entry: tuple[str, ...] = ("-m", "hrljax.train")) -> dict:
  """Both phases (module docstring) under `root`, each a `python <entry> <flags> --run DIR`;
  the report."""
  env = {**os.environ, cache.ENV_VAR: os.path.join(root, "cache")}
  train = [sys.executable, *entry, *flags]
  cold_dir, warm_dir = os.path.join(root, "cold"), os.path.join(root, "warm")
  # The members each evaluation has: from the run's config, written before any metrics record.
  size = functools.cache(lambda: rundir.load_config(cold_dir).population_size)
  solved = lambda rs: solved_at(rs, threshold, size()) if rs else None
  dirs = {"cold": cold_dir, "warm": warm_dir}
  phases = {name: watch([*train, "--run", run_dir], run_dir, env, limit_s,
                        lambda rs: solved(rs) is not None)
            for name, run_dir in dirs.items()}
  for name, phase in phases.items():
    if phase["exit"] != 0:
      raise UserError(f"the {name} run {dirs[name]} failed (exit status {phase['exit']})")
  summaries = {name: rundir.read_summary(run_dir) or {} for name, run_dir in dirs.items()}
  report = {"flags": flags, "threshold": threshold, "limit_s": limit_s,
            "device": summaries["cold"].get("device")}
  for name, phase in phases.items():
    summary = summaries[name]
    found = solved(phase["records"])
    report[name] = {"first_eval_s": phase["first_eval_s"],
                    "compile_s": _compile_seconds(summary),
                    "first_update_s": summary.get("first_update_seconds"),
                    "solve_s": phase["stopped_s"] if found else None, "solved": found,
                    "last_eval_success": (last_success(phase["records"], size())
                                          if phase["records"] else None)}
  return report


def _compile_seconds(summary: dict) -> float | None:
  """The seconds a run spent making its training functions ready (None: not recorded)."""
  return (summary.get("compile") or {}).get("seconds")


def _seconds(x: float | None) -> str:
  return "-" if x is None else f"{x:.1f} s"


def _reach(report: dict, phase: dict) -> str:
  """How the phase's run came to the threshold, or that it did not."""
  goal, solved = f"held-out success >= {report['threshold']:.0%}", phase["solved"]
  if solved:
    return (f"{goal} after {_seconds(phase['solve_s'])} ({solved['env_steps']:,} env steps, "
            f"update {solved['update']}, {solved['success']:.0%})")
  return (f"{goal} not reached in {report['limit_s']:.0f} s (last evaluation "
          f"{phase['last_eval_success']})")


def describe(report: dict) -> list[str]:
  """The report in lines: the device, then per phase its reach and start-up."""
  return [f"{report['device']}:",
          *(f"{name} cache: {_reach(report, report[name])}; first evaluation "
            f"{_seconds(report[name]['first_eval_s'])} (compiles "
            f"{_seconds(report[name]['compile_s'])}), first update "
            f"{_seconds(report[name]['first_update_s'])}" for name in ("cold", "warm"))]


def main(argv: list[str]) -> int:
  split = argv.index("--") if "--" in argv else len(argv)
  p = ArgumentParser(prog="experiments.time_to_solve", description=__doc__.split("\n\n")[0])
  p.add_argument("--root", default=os.path.join(
      "runs", f"time-to-solve-{time.strftime('%Y%m%d-%H%M%S')}"))
  p.add_argument("--threshold", type=float, default=0.9,
                 help="held-out success that counts as solved (default 0.9)")
  p.add_argument("--limit-s", type=float, default=540.0,
                 help="seconds each of the two runs may take before it is stopped (default 540)")
  p.add_argument("--out", default=None, help="the JSON report (default ROOT/report.json)")
  args, flags = p.parse_args(argv[:split]), argv[split + 1:]
  if "--run" in flags:
    raise UserError("give the runs' folder as --root (before --), not --run")
  if not 0.0 <= args.threshold <= 1.0:
    raise UserError(f"--threshold must be in [0, 1], got {args.threshold}")
  if args.limit_s <= 0:
    raise UserError(f"--limit-s must be positive, got {args.limit_s}")
  if os.path.exists(args.root):
    raise UserError(f"{args.root} exists: give a new --root (its cache must start empty)")
  report = measure(args.root, flags, args.threshold, args.limit_s)
  out = args.out or os.path.join(args.root, "report.json")
  os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
  configio.write_atomic(out, json.dumps(report, indent=2))
  for line in describe(report):
    print(line)
  print(f"report: {out}")
  return 0


if __name__ == "__main__":
  sys.exit(cli(main))
