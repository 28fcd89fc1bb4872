"""Summarises run directories into a comparison: a markdown table, a JSON file and one plot of
held-out success against env steps.

    python -m experiments.summarize RUNS_ROOT OUT_PREFIX [--baseline NAME]

writes OUT_PREFIX.md, OUT_PREFIX.json and OUT_PREFIX.png. `--baseline` names the run (a
folder under RUNS_ROOT) the others are compared with: the env steps each needs to first reach
50% held-out success, and whether its success is at least the baseline's at every evaluation.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hrljax.run import metrics  # noqa: E402
from hrljax.run.loop import SUMMARY_FILE, load_config  # noqa: E402


def curve(run_dir: str) -> list[tuple[int, float, float]]:
  """(env steps, held-out success, held-out return) of every evaluation of a run."""
  return [(r["env_steps"], r["success"], r["return"]) for r in metrics.read(run_dir)
          if r["kind"] == "eval"]


def first_reaching(points, level: float) -> int | None:
  return next((s for s, succ, _ in points if succ >= level), None)


def at_least_everywhere(points, base) -> bool:
  """Whether success >= the baseline's at every evaluation step both have."""
  b = {s: succ for s, succ, _ in base}
  return all(succ >= b[s] for s, succ, _ in points if s in b)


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
    source = os.path.join(args.root, d, "source.json")
    src = json.load(open(source)) if os.path.exists(source) else None
    entry = {"body": cfg.body, "agent": cfg.agent, "env_steps": summary["env_steps"],
             "wall_seconds": summary["wall_seconds"], "device": summary["device"],
             "final_success": pts[-1][1], "final_return": pts[-1][2],
             "steps_to_50": first_reaching(pts, 0.5), "steps_to_90": first_reaching(pts, 0.9),
             "source": src, "curve": pts}
    if base is not None and d != args.baseline:
      entry["at_least_baseline_everywhere"] = at_least_everywhere(pts, base)
    data[d] = entry
    fmt = lambda s: "never" if s is None else f"{s:,}"
    rows.append(f"| {d} | {cfg.body} | {cfg.agent} | {src['hl'] if src else '-'} | "
                f"{src['ll'] if src else '-'} | {summary['env_steps']:,} | "
                f"{summary['wall_seconds']:.0f} | {fmt(entry['steps_to_50'])} | "
                f"{fmt(entry['steps_to_90'])} | {100 * entry['final_success']:.0f}% | "
                f"{entry['final_return']:.1f} | "
                f"{entry.get('at_least_baseline_everywhere', '-')} |")
  device = next(iter(data.values()))["device"]
  lines = [f"# {os.path.basename(args.out)} ({device})", "",
           f"Runs under `{args.root}`; held-out success from each run's evaluations.", "",
           "| run | body | agent | HL | LL | env steps | wall s | steps to 50% | steps to 90% "
           "| final success | final return | >= baseline at every eval |",
           "|---|---|---|---|---|---:|---:|---:|---:|---:|---:|---|", *rows]
  if args.baseline:
    lines += ["", f"Baseline: `{args.baseline}`."]
  with open(args.out + ".md", "w") as f:
    f.write("\n".join(lines) + "\n")
  with open(args.out + ".json", "w") as f:
    json.dump(data, f, indent=2)
  fig, ax = plt.subplots(figsize=(8, 4.5))
  for d in runs:
    pts = curves[d]
    ax.plot([s for s, _, _ in pts], [100 * v for _, v, _ in pts], "o-", ms=3, label=d)
  ax.set(xlabel="env steps", ylabel="held-out success (%)", ylim=(-2, 102),
         title=os.path.basename(args.out))
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(args.out + ".png", dpi=100)
  print("\n".join(lines))
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
