"""Summarises run directories into a comparison: a markdown table, a JSON file and a plot of
held-out success and return against env steps.

    python -m experiments.summarize RUNS_ROOT OUT_PREFIX [--baseline NAME]

writes OUT_PREFIX.md, OUT_PREFIX.json and OUT_PREFIX.png (an existing OUT_PREFIX.md keeps its
hand-written sections: everything from its first `## ` heading on). `--baseline` names the run (a
folder under RUNS_ROOT) the others are compared with: the env steps each needs to first reach
50% held-out success (and whether that is at most half the baseline's), and whether its success
and its return are at least the baseline's at every evaluation both have.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hrljax.run import configio, metrics, source  # noqa: E402
from hrljax.run.rundir import SUMMARY_FILE, load_config  # noqa: E402


def curve(run_dir: str) -> list[tuple[int, float, float]]:
  """(env steps, held-out success, held-out return) of every evaluation of a run."""
  return [(r["env_steps"], r["success"], r["return"]) for r in metrics.read(run_dir)
          if r["kind"] == "eval"]


def first_reaching(points, level: float) -> int | None:
  return next((s for s, succ, _ in points if succ >= level), None)


def at_least_everywhere(points, base, column: int = 1) -> bool:
  """Whether success (column 1) or return (column 2) is >= the baseline's at every evaluation
  step both runs have."""
  b = {p[0]: p[column] for p in base}
  return all(p[column] >= b[p[0]] for p in points if p[0] in b)


def _baseline_steps(base_steps: int | None, base_trained: int) -> tuple[int, bool]:
  """The env steps a baseline took to reach a level, and whether it did (True); one that never
  reached it in its `base_trained` env steps would take more than those."""
  return (base_steps, True) if base_steps is not None else (base_trained, False)


def within_half(steps: int | None, base_steps: int | None, base_trained: int) -> bool:
  """Whether a run reached a level in at most half the baseline's env steps. A baseline that
  never reached it in its `base_trained` env steps would reach it later, if at all, so the run
  is within half only when it took at most half of those; a run that never reached it never is.
  """
  if steps is None:
    return False
  return 2 * steps <= _baseline_steps(base_steps, base_trained)[0]


def half_verdict(steps: int | None, base_steps: int | None, base_trained: int) -> str:
  """`within_half` as 'yes' or 'no', or 'not shown' where the run reached the level, the
  baseline never did and the run took more than half the baseline's trained steps."""
  if within_half(steps, base_steps, base_trained):
    return "yes"
  return "not shown" if steps is not None and base_steps is None else "no"


def ratio_bound(steps: int | None, base_steps: int | None,
                base_trained: int) -> tuple[float | None, bool]:
  """A run's env steps to a level over its baseline's, and whether that is the ratio itself
  (True) or a bound above it (False): a baseline that never reached the level in its
  `base_trained` env steps would take more, so `steps / base_trained` exceeds the ratio. None
  (and False) where the run never reached the level."""
  if steps is None:
    return None, False
  base, reached = _baseline_steps(base_steps, base_trained)
  return steps / base, reached


def sooner(steps: int | None, base_steps: int | None, base_trained: int) -> bool:
  """Whether a run reached a level in fewer env steps than its baseline: against a baseline
  that never reached it, when the run took at most the `base_trained` steps the baseline did
  not reach it in."""
  if steps is None:
    return False
  base, reached = _baseline_steps(base_steps, base_trained)
  return steps < base if reached else steps <= base


def median_ratio(bounds: list[tuple[float | None, bool]]) -> tuple[float | None, bool]:
  """The median of `ratio_bound`s over seeds, and whether it is the median itself (True) or a
  bound above it (False). A seed whose run never reached the level counts as infinitely slow,
  which is above its true ratio too, so the median of the bounds is above the median of the
  ratios. None where the median falls on seeds that never reached it (or there are none)."""
  if not bounds:
    return None, False
  m = float(np.median([np.inf if r is None else r for r, _ in bounds]))
  exact = all(e for _, e in bounds)
  return (m, exact) if np.isfinite(m) else (None, False)


def half_the_steps(steps: int | None, base_steps: int | None, base_trained: int) -> str:
  """`half_verdict`, with why where the run or the baseline never reached the level."""
  if steps is None:
    return "no (never reached)"
  verdict = half_verdict(steps, base_steps, base_trained)
  if base_steps is None:
    return f"{verdict} (baseline never reached it in {base_trained:,} steps)"
  return verdict


def source_of(run_dir: str) -> dict | None:
  """A transfer run's `source.json`, validated (`hrljax.run.source.read`), as a dict (None for
  a run trained from scratch)."""
  src = source.read(run_dir)
  return None if src is None else configio.to_dict(src)


NOTES_HEADING = "## "
"""A generated table ends before the first line starting with this; what follows it in an
existing file (how it was run, what it shows) is written by hand and kept."""


def write_markdown(path: str, text: str) -> None:
  """Writes the generated `text` to `path`, keeping the hand-written sections (from the first
  `NOTES_HEADING` line on) of the file already there."""
  notes = []
  if os.path.exists(path):
    with open(path) as f:
      lines = f.read().splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith(NOTES_HEADING)), None)
    notes = lines[start:] if start is not None else []
  with open(path, "w") as f:
    f.write(text.rstrip("\n") + "\n" + ("\n" + "\n".join(notes) + "\n" if notes else ""))


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser()
  p.add_argument("root")
  p.add_argument("out")
  p.add_argument("--baseline", default=None)
  args = p.parse_args(argv)
  runs = sorted(d for d in os.listdir(args.root)
                if os.path.isfile(os.path.join(args.root, d, SUMMARY_FILE)))
  if not runs:
    print(f"error: no finished runs under {args.root}", file=sys.stderr)
    return 2
  curves = {d: curve(os.path.join(args.root, d)) for d in runs}
  base = curves.get(args.baseline) if args.baseline else None
  rows, data = [], {}
  for d in runs:
    cfg = load_config(os.path.join(args.root, d))
    summary = json.load(open(os.path.join(args.root, d, SUMMARY_FILE)))
    pts = curves[d]
    src = source_of(os.path.join(args.root, d))
    entry = {"body": cfg.body, "agent": cfg.agent, "env_steps": summary["env_steps"],
             "wall_seconds": summary["wall_seconds"], "device": summary["device"],
             "final_success": pts[-1][1], "final_return": pts[-1][2],
             "steps_to_50": first_reaching(pts, 0.5), "steps_to_90": first_reaching(pts, 0.9),
             "source": src, "curve": pts}
    if base is not None and d != args.baseline:
      entry["success_at_least_baseline_everywhere"] = at_least_everywhere(pts, base, 1)
      entry["return_at_least_baseline_everywhere"] = at_least_everywhere(pts, base, 2)
      entry["half_the_baseline_steps_to_50"] = half_the_steps(
          entry["steps_to_50"], first_reaching(base, 0.5), base[-1][0])
    data[d] = entry
    fmt = lambda s: "never" if s is None else f"{s:,}"
    rows.append(f"| {d} | {cfg.body} | {cfg.agent} | {(src['hl'] or '-') if src else '-'} | "
                f"{src['ll'] if src else '-'} | {summary['env_steps']:,} | "
                f"{fmt(entry['steps_to_50'])} | {fmt(entry['steps_to_90'])} | "
                f"{100 * entry['final_success']:.0f}% | {entry['final_return']:.1f} | "
                f"{entry.get('success_at_least_baseline_everywhere', '-')} | "
                f"{entry.get('return_at_least_baseline_everywhere', '-')} | "
                f"{entry.get('half_the_baseline_steps_to_50', '-')} |")
  device = next(iter(data.values()))["device"]
  lines = [f"# {os.path.basename(args.out)} ({device})", "",
           f"Runs under `{args.root}`; held-out success and return from each run's "
           "evaluations; the comparisons are with the baseline at the evaluation steps both "
           "runs have. Wall times are in the JSON (runs that shared a GPU or resumed across "
           "calls have no comparable wall time).", "",
           "| run | body | agent | HL | LL | env steps | steps to 50% | steps to 90% "
           "| final success | final return | success >= baseline at every eval "
           "| return >= baseline at every eval | 50% in <= half the baseline's steps |",
           "|---|---|---|---|---|---:|---:|---:|---:|---:|---|---|---|", *rows]
  if args.baseline:
    lines += ["", f"Baseline: `{args.baseline}`."]
  write_markdown(args.out + ".md", "\n".join(lines))
  with open(args.out + ".json", "w") as f:
    json.dump(data, f, indent=2)
  fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(12, 4.5))
  for d in runs:
    pts = curves[d]
    steps = [p[0] for p in pts]
    ax_s.plot(steps, [100 * p[1] for p in pts], "o-", ms=3, label=d)
    ax_r.plot(steps, [p[2] for p in pts], "o-", ms=3, label=d)
  ax_s.set(xlabel="env steps", ylabel="held-out success (%)", ylim=(-2, 102))
  ax_r.set(xlabel="env steps", ylabel="held-out return")
  for ax in (ax_s, ax_r):
    ax.grid(alpha=0.3)
  ax_s.legend(fontsize=8)
  fig.suptitle(f"{os.path.basename(args.out)} ({device})")
  fig.tight_layout()
  fig.savefig(args.out + ".png", dpi=100)
  print("\n".join(lines))
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
