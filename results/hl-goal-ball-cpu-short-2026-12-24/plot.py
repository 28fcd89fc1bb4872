"""Held-out success and the HL's value loss of this page's three runs, per member.

    python results/hl-goal-ball-cpu-short-2026-12-24/plot.py RUNS_DIR OUT.png

RUNS_DIR holds `terminal/`, `hl-bootstrap/` and `hl-goal-reward-100/` (this page's runs.tgz,
extracted).
"""

from __future__ import annotations

import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ARMS = (("terminal", "default (the HL's return ends at the goal)", "tab:blue"),
        ("hl-bootstrap", "return going on at the goal (patch)", "tab:red"),
        ("hl-goal-reward-100", "--hl-goal-reward 100", "tab:green"))


def main(runs: str, out: str) -> None:
  fig, (success, value) = plt.subplots(1, 2, figsize=(11, 4))
  for arm, label, color in ARMS:
    rows = [json.loads(line) for line in open(os.path.join(runs, arm, "metrics.jsonl"))]
    for m in sorted({r["member"] for r in rows}):
      ev = [r for r in rows if r.get("kind") == "eval" and r["member"] == m]
      tr = [r for r in rows if r.get("kind") == "train" and r["member"] == m]
      kw = dict(color=color, alpha=0.8, label=label if m == 0 else None)
      success.plot([r["env_steps"] for r in ev], [r["success"] for r in ev], **kw)
      value.plot([r["env_steps"] for r in tr], [max(r["hl/value"], 1e-3) for r in tr], **kw)
  success.set(xlabel="env steps per member", ylabel="held-out success", ylim=(-0.02, 1.02))
  value.set(xlabel="env steps per member", ylabel="HL value loss", yscale="log")
  success.legend(loc="upper left")
  fig.suptitle("ball, short arena, seeds 0-2 (one line per member)")
  fig.tight_layout()
  fig.savefig(out, dpi=110)


if __name__ == "__main__":
  main(*sys.argv[1:3])
