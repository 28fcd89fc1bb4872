"""The learning-curve PNG of a run, drawn from its metrics file."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from hrljax.run import metrics  # noqa: E402

CURVE_FILE = "learning_curve.png"


def learning_curve(run_dir: str, title: str) -> str:
  """Plots episode return (training episodes and held-out evaluations) and held-out success
  rate against env steps into `<run_dir>/learning_curve.png`; returns the path."""
  records = metrics.read(run_dir)
  train = [r for r in records if r["kind"] == "train" and r.get("episodes", 0) > 0]
  evals = [r for r in records if r["kind"] == "eval"]
  fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4))
  if train:
    ax_r.plot([r["env_steps"] for r in train], [r["episode_return"] for r in train],
              alpha=0.4, label="training episodes")
  if evals:
    steps = [r["env_steps"] for r in evals]
    ax_r.plot(steps, [r["return"] for r in evals], "o-", label="held-out eval")
    ax_s.plot(steps, [100 * r["success"] for r in evals], "o-", color="C2",
              label="held-out eval")
  if train:
    ax_s.plot([r["env_steps"] for r in train], [100 * r["success"] for r in train],
              alpha=0.4, color="C1", label="training episodes")
  ax_r.set(xlabel="env steps", ylabel="episode return (task reward)")
  ax_s.set(xlabel="env steps", ylabel="success rate (%)", ylim=(-2, 102))
  for ax in (ax_r, ax_s):
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
  fig.suptitle(title)
  fig.tight_layout()
  path = os.path.join(run_dir, CURVE_FILE)
  tmp = path + ".tmp.png"
  fig.savefig(tmp, dpi=100)
  plt.close(fig)
  os.replace(tmp, path)
  return path
