"""What a run records: one JSON line per update and per evaluation in `metrics.jsonl`, the same
scalars in TensorBoard, and a tqdm progress bar with steps, steps/s, return, success and ETA."""

from __future__ import annotations

import json
import os
from typing import Any

import jax
import numpy as np
import tqdm
from tensorboardX import SummaryWriter

METRICS_FILE = "metrics.jsonl"


def flat_scalars(tree: Any, prefix: str = "") -> dict[str, float]:
  """Scalar leaves of a pytree as {'a/b': float}, named by their attribute paths."""
  out = {}
  for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
    name = "/".join(str(getattr(p, "name", getattr(p, "key", p))) for p in path)
    out[prefix + name] = float(np.asarray(leaf))
  return out


def read(run_dir: str) -> list[dict]:
  """Every record of a run's metrics file (empty when there is none)."""
  path = os.path.join(run_dir, METRICS_FILE)
  if not os.path.exists(path):
    return []
  with open(path) as f:
    return [json.loads(line) for line in f if line.strip()]


class MetricsLog:
  """Appends records to `metrics.jsonl` and TensorBoard; on resume from update `start`, drops
  the records of later updates (written after the checkpoint that is resumed)."""

  def __init__(self, run_dir: str, start: int):
    self.path = os.path.join(run_dir, METRICS_FILE)
    kept = [r for r in read(run_dir) if r["update"] <= start]
    tmp = self.path + ".tmp"
    with open(tmp, "w") as f:
      f.writelines(json.dumps(r) + "\n" for r in kept)
    os.replace(tmp, self.path)
    self._file = open(self.path, "a")
    self._tb = SummaryWriter(os.path.join(run_dir, "tensorboard"), purge_step=start + 1)

  def write(self, kind: str, update: int, env_steps: int, scalars: dict[str, float]) -> None:
    """One record of `kind` ('train' or 'eval')."""
    record = {"kind": kind, "update": update, "env_steps": env_steps, **scalars}
    self._file.write(json.dumps(record) + "\n")
    self._file.flush()
    for name, value in scalars.items():
      if np.isfinite(value):
        self._tb.add_scalar(f"{kind}/{name}", value, env_steps)

  def close(self) -> None:
    self._file.close()
    self._tb.close()


class Progress:
  """A tqdm bar over env steps showing steps/s, ETA, recent episode return and success."""

  def __init__(self, total: int, initial: int, desc: str):
    self._bar = tqdm.tqdm(total=total, initial=initial, desc=desc, unit="step",
                          unit_scale=True, dynamic_ncols=True, mininterval=5.0,
                          smoothing=0.1)

  def advance(self, steps: int, **postfix: float | str) -> None:
    self._bar.set_postfix({k: (f"{v:.3g}" if isinstance(v, float) else v)
                           for k, v in postfix.items()}, refresh=False)
    self._bar.update(steps)

  def write(self, line: str) -> None:
    self._bar.write(line)

  def close(self) -> None:
    self._bar.close()
