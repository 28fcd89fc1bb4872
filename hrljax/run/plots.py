"""The learning-curve PNG of a run, drawn from its metrics file."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hrljax.run import metrics  # noqa: E402

CURVE_FILE = "learning_curve.png"


def _member_series(records: list[dict], kind: str, field: str,
                   member: int) -> tuple[np.ndarray, np.ndarray]:
  rows = [r for r in records if r["kind"] == kind and metrics.member_of(r) == member
          and (kind == "eval" or r.get("episodes", 0) > 0)]
  return (np.array([r["env_steps"] for r in rows], dtype=float),
          np.array([r[field] for r in rows], dtype=float))


def _population_band(ax, records: list[dict], field: str, scale: float, color: str,
                     label: str) -> None:
  """Each member's held-out `field` thin, their mean bold and their min-max range shaded (at
  the evaluation steps every member has)."""
  series = [_member_series(records, "eval", field, i) for i in metrics.members(records)]
  series = [(x, y * scale) for x, y in series if len(x)]
  if not series:
    return
  for x, y in series:
    ax.plot(x, y, color=color, alpha=0.3, lw=0.8)
  steps = sorted(set.intersection(*(set(x.tolist()) for x, _ in series)))
  table = np.array([[dict(zip(x.tolist(), y.tolist()))[s] for s in steps] for x, y in series])
  ax.fill_between(steps, table.min(0), table.max(0), color=color, alpha=0.2)
  ax.plot(steps, table.mean(0), "o-", color=color, ms=3,
          label=f"{label}: mean of {len(series)} members, min-max band")


def learning_curve(run_dir: str, title: str) -> str:
  """Plots episode return (training episodes and held-out evaluations) and held-out success
  rate against env steps into `<run_dir>/learning_curve.png`; returns the path. A population's
  members are drawn thin, with their mean and min-max band.

  The training-episode success counts the episodes that ended since the last evaluation, and
  short successful episodes end more often than long failed ones: it reads higher than the
  held-out success. The held-out evaluation (one full greedy episode per env) is the measure."""
  records = metrics.read(run_dir)
  size = len(metrics.members(records))
  fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4))
  if size <= 1:
    tx, tr = _member_series(records, "train", "episode_return", 0)
    _, ts = _member_series(records, "train", "success", 0)
    ex, er = _member_series(records, "eval", "return", 0)
    _, es = _member_series(records, "eval", "success", 0)
    if len(tx):
      ax_r.plot(tx, tr, alpha=0.4, label="training episodes (ended since last eval)")
    if len(ex):
      ax_r.plot(ex, er, "o-", label="held-out eval")
      ax_s.plot(ex, 100 * es, "o-", color="C2", label="held-out eval")
    if len(tx):
      ax_s.plot(tx, 100 * ts, alpha=0.4, color="C1",
                label="training episodes (ended since last eval; biased up)")
  else:
    _population_band(ax_r, records, "return", 1.0, "C0", "held-out eval")
    _population_band(ax_s, records, "success", 100.0, "C2", "held-out eval")
  ax_r.set(xlabel="env steps (per member)", ylabel="episode return (task reward)")
  ax_s.set(xlabel="env steps (per member)", ylabel="success rate (%)", ylim=(-2, 102))
  for ax in (ax_r, ax_s):
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
      ax.legend(loc="upper left", fontsize=8)
  fig.suptitle(title)
  fig.tight_layout()
  path = os.path.join(run_dir, CURVE_FILE)
  tmp = path + ".tmp.png"
  fig.savefig(tmp, dpi=100)
  plt.close(fig)
  os.replace(tmp, path)
  return path
