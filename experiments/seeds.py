"""Summarises one study repeated over seeds: a markdown table, a JSON file and a plot of the
mean held-out success (with the seeds' range) against env steps.

    python -m experiments.seeds OUT_PREFIX ROOT [ROOT ...] --baseline NAME

Each ROOT holds one seed's run folders under the same names (single-seed runs, as the shell
drivers that `experiments/study.py` replaced made them). For every run name it gives, per seed,
the env steps to first reach 50% held-out success and their ratio to the baseline's, how many
seeds meet each of the issue's two targets against the same seed's baseline (success at least
the baseline's at every evaluation; 50% in at most half the baseline's steps), and whether the
seeds' mean success is at least the baseline's mean at every evaluation step all seeds share.
Runs of another body than the baseline's (the source) get their steps to 50% and final success
only.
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

from experiments.summarize import (at_least_everywhere, curve, first_reaching,  # noqa: E402
                                   source_of, within_half, write_markdown)
from hrljax.run.rundir import SUMMARY_FILE, load_config  # noqa: E402


def _finished(root: str) -> set[str]:
  return {d for d in os.listdir(root) if os.path.isfile(os.path.join(root, d, SUMMARY_FILE))}


def _seed(root: str, name: str) -> int:
  return load_config(os.path.join(root, name)).seed


def _mean_curve(curves: list[list[tuple[int, float, float]]]) -> tuple[np.ndarray, np.ndarray]:
  """(steps, success (seeds, steps)) at the evaluation steps every curve has."""
  common = sorted(set.intersection(*({p[0] for p in c} for c in curves)))
  table = np.array([[dict((p[0], p[1]) for p in c)[s] for s in common] for c in curves])
  return np.array(common), table


def _fmt_steps(s: int | None) -> str:
  return "never" if s is None else f"{s / 1e3:,.0f}k"


def _ratio(steps: int | None, base: int | None) -> str:
  if steps is None:
    return "never"
  if base is None:
    return "(baseline never)"
  return f"{steps / base:.2f}"


def summarize(roots: list[str], baseline: str) -> dict:
  """The per-run, per-seed comparison of `roots` (one per seed) with run `baseline`."""
  names = sorted(set.intersection(*(_finished(r) for r in roots)))
  if baseline not in names:
    raise SystemExit(f"error: {baseline} is not finished under every root")
  seeds = [_seed(r, baseline) for r in roots]
  base = [curve(os.path.join(r, baseline)) for r in roots]
  base_steps, base_table = _mean_curve(base)
  base50 = [first_reaching(b, 0.5) for b in base]
  body = load_config(os.path.join(roots[0], baseline)).body
  data = {"seeds": seeds, "roots": roots, "baseline": baseline, "runs": {}, "others": {}}
  for name in names:
    curves = [curve(os.path.join(r, name)) for r in roots]
    to50 = [first_reaching(c, 0.5) for c in curves]
    final = [c[-1][1] for c in curves]
    if load_config(os.path.join(roots[0], name)).body != body:
      data["others"][name] = {"steps_to_50": to50, "final_success": final}
      continue
    steps, table = _mean_curve(curves)
    shared = np.isin(steps, base_steps)
    mean, base_mean = table.mean(0)[shared], base_table.mean(0)[np.isin(base_steps, steps)]
    below = [int(s) for s, m, bm in zip(steps[shared], mean, base_mean) if m < bm - 1e-9]
    src = source_of(os.path.join(roots[0], name))
    data["runs"][name] = {
        "body": body, "hl": src["hl"] if src else None, "ll": src["ll"] if src else None,
        "steps_to_50": to50, "ratio_to_baseline_50": [_ratio(s, b) for s, b in zip(to50, base50)],
        "final_success": final,
        "seeds_at_least_baseline_everywhere": sum(at_least_everywhere(c, b)
                                                  for c, b in zip(curves, base)),
        "seeds_half_the_steps": sum(within_half(s, b, c[-1][0])
                                    for s, b, c in zip(to50, base50, base)),
        "mean_at_least_baseline_mean_everywhere": not below,
        "mean_below_baseline_mean_at": below,
        "mean_steps_to_50": next((int(s) for s, m in zip(steps, table.mean(0)) if m >= 0.5),
                                 None),
        "curve_steps": steps.tolist(), "curve_mean": table.mean(0).tolist(),
        "curve_min": table.min(0).tolist(), "curve_max": table.max(0).tolist()}
  return data


def markdown(data: dict, title: str) -> str:
  n = len(data["seeds"])
  seeds = ", ".join(map(str, data["seeds"]))
  lines = [f"# {title}", "",
           f"Seeds {seeds} (one folder each: {', '.join(f'`{r}`' for r in data['roots'])}); "
           f"baseline `{data['baseline']}`, compared seed by seed and by the mean over the "
           f"{n} seeds at the evaluation steps all share.", "",
           "| run | HL | LL | steps to 50%, per seed | ratio to baseline, per seed "
           "| mean curve first >= 50% | final success, per seed "
           f"| seeds >= baseline at every eval (of {n}) | seeds 50% in <= half (of {n}) "
           "| mean >= baseline mean at every eval |",
           "|---|---|---|---|---|---:|---|---:|---:|---|"]
  for name, r in data["runs"].items():
    below = r["mean_below_baseline_mean_at"]
    every = "yes" if not below else f"no ({len(below)} evals below)"
    lines.append(
        f"| {name} | {r['hl'] or '-'} | {r['ll'] or '-'} | "
        f"{' / '.join(_fmt_steps(s) for s in r['steps_to_50'])} | "
        f"{' / '.join(r['ratio_to_baseline_50'])} | {_fmt_steps(r['mean_steps_to_50'])} | "
        f"{' / '.join(f'{100 * s:.0f}%' for s in r['final_success'])} | "
        f"{r['seeds_at_least_baseline_everywhere'] if name != data['baseline'] else '-'} | "
        f"{r['seeds_half_the_steps'] if name != data['baseline'] else '-'} | "
        f"{every if name != data['baseline'] else '-'} |")
  for name, r in data["others"].items():
    lines += ["", f"`{name}` (another body, e.g. the source): steps to 50% "
              f"{' / '.join(_fmt_steps(x) for x in r['steps_to_50'])}, final success "
              f"{' / '.join(f'{100 * x:.0f}%' for x in r['final_success'])}."]
  return "\n".join(lines) + "\n"


def plot(data: dict, path: str, title: str) -> None:
  fig, ax = plt.subplots(figsize=(8, 4.5))
  for name, r in data["runs"].items():
    steps = np.array(r["curve_steps"])
    line, = ax.plot(steps, 100 * np.array(r["curve_mean"]), "-", label=name)
    ax.fill_between(steps, 100 * np.array(r["curve_min"]), 100 * np.array(r["curve_max"]),
                    color=line.get_color(), alpha=0.15)
  ax.set(xlabel="env steps", ylabel="held-out success (%), mean and range over seeds",
         ylim=(-2, 102), title=title)
  ax.grid(alpha=0.3)
  ax.legend(fontsize=8)
  fig.tight_layout()
  fig.savefig(path, dpi=100)


def main(argv: list[str]) -> int:
  p = argparse.ArgumentParser()
  p.add_argument("out")
  p.add_argument("roots", nargs="+")
  p.add_argument("--baseline", required=True)
  args = p.parse_args(argv)
  missing = [r for r in args.roots if not os.path.isdir(r)]
  if missing:
    print(f"error: no such folder: {', '.join(missing)}", file=sys.stderr)
    return 2
  data = summarize(args.roots, args.baseline)
  title = os.path.basename(args.out)
  text = markdown(data, title)
  write_markdown(args.out + ".md", text)
  with open(args.out + ".json", "w") as f:
    json.dump(data, f, indent=2)
  plot(data, args.out + ".png", title)
  print(text)
  return 0


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
