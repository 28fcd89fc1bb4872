"""experiments.determinism on hand-written runs: what `compare` reports, bitwise or not."""

import json
import os

import jax
import jax.numpy as jnp
import pytest

from experiments import determinism
from hrljax.run import checkpoint
from hrljax.run.errors import cli


def _run(path: str, w: list[float], total: float, seconds: float) -> str:
  """A run directory with one checkpoint (an LL weight `w`) and one train record."""
  checkpoint.save(os.path.join(path, "checkpoints"), checkpoint.Checkpoint(
      hl=None, ll={"w": jnp.asarray(w)}, rng=jax.random.PRNGKey(0), update=jnp.int32(3)))
  record = {"kind": "train", "update": 1, "env_steps": 80, "member": 0, "ll/total": total,
            "seconds": seconds}
  with open(os.path.join(path, "metrics.jsonl"), "w") as f:
    f.write(json.dumps(record) + "\n")
  return path


def test_compare_reports_bitwise_runs_and_the_largest_gaps(tmp_path):
  a = _run(str(tmp_path / "a"), [1.0, 2.0], 0.5, seconds=1.0)
  same = _run(str(tmp_path / "same"), [1.0, 2.0], 0.5, seconds=9.0)
  other = _run(str(tmp_path / "other"), [1.0, 2.5], 0.75, seconds=1.0)
  report = determinism.compare(a, same)
  assert report["params"]["bitwise"] and report["metrics"]["bitwise"]  # timings left out
  assert report["params"]["compared"] == 3 and report["metrics"]["compared"] == 1
  report = determinism.compare(a, other)
  p, m = report["params"], report["metrics"]
  assert not p["bitwise"] and p["differing"] == 1 and p["worst"] == "['ll']['w']"
  assert p["max_abs"] == pytest.approx(0.5) and p["max_rel"] == pytest.approx(0.2)
  assert not m["bitwise"] and m["max_abs"] == pytest.approx(0.25)
  assert determinism.describe("parameters", p) == (
      "parameters: 1 of 3 differ; max abs 0.5 (['ll']['w']), max rel 0.2")


def test_the_run_folders_are_its_own(capsys):
  assert cli(determinism.main, ["--", "--run", "x"]) == 2
  assert "give the run's folder as --root" in capsys.readouterr().err
