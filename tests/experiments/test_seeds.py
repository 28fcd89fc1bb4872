"""The multi-seed summary of `experiments/seeds.py` on hand-written run folders."""

import json
import os

import pytest

from experiments import seeds
from hrljax.hrl.config import TrainConfig
from hrljax.run import configio

STEPS = (0, 100_000, 200_000, 300_000)


def _run(root, name: str, body: str, seed: int, success, source=None) -> None:
  d = os.path.join(root, name)
  os.makedirs(d)
  configio.save(TrainConfig(body=body, seed=seed), os.path.join(d, "config.json"))
  with open(os.path.join(d, "metrics.jsonl"), "w") as f:
    for u, (s, x) in enumerate(zip(STEPS, success)):
      f.write(json.dumps({"kind": "eval", "update": u, "env_steps": s, "success": x,
                          "return": 10 * x}) + "\n")
  with open(os.path.join(d, "summary.json"), "w") as f:
    json.dump({"complete": True}, f)
  if source:
    with open(os.path.join(d, "source.json"), "w") as f:
      json.dump(source, f)


@pytest.fixture
def two_seeds(tmp_path):
  """Seed 0: transfer reaches 50% at 100k (scratch at 300k). Seed 1: transfer at 200k (scratch
  at 200k), and below scratch at 300k, where the mean over both seeds is below scratch's too."""
  roots = [str(tmp_path / "s0"), str(tmp_path / "s1")]
  frozen = {"source_run": "runs/ball", "source_update": 3, "src": "ball", "dst": "damaged-ball",
            "hl": "frozen", "ll": "fresh"}
  _run(roots[0], "scratch", "damaged-ball", 0, (0, 0, 0.25, 0.75))
  _run(roots[0], "frozen", "damaged-ball", 0, (0, 0.5, 1, 1), frozen)
  _run(roots[0], "ball", "ball", 0, (0, 1, 1, 1))
  _run(roots[1], "scratch", "damaged-ball", 1, (0, 0, 0.5, 1))
  _run(roots[1], "frozen", "damaged-ball", 1, (0, 0.25, 0.75, 0.5), frozen)
  _run(roots[1], "ball", "ball", 1, (0, 0, 0.5, 1))
  return roots


def test_per_seed_steps_ratios_and_target_counts(two_seeds):
  data = seeds.summarize(two_seeds, "scratch")
  assert data["seeds"] == [0, 1]
  r = data["runs"]["frozen"]
  assert r["steps_to_50"] == [100_000, 200_000]
  assert r["ratio_to_baseline_50"] == ["0.33", "1.00"]
  assert r["seeds_at_least_baseline_everywhere"] == 1
  assert r["seeds_half_the_steps"] == 1
  assert r["curve_mean"] == [0, 0.375, 0.875, 0.75]
  assert r["curve_min"] == [0, 0.25, 0.75, 0.5] and r["curve_max"] == [0, 0.5, 1, 1]
  assert r["mean_steps_to_50"] == 200_000
  assert r["mean_at_least_baseline_mean_everywhere"] is False
  assert r["mean_below_baseline_mean_at"] == [300_000]
  assert data["runs"]["scratch"]["curve_mean"] == [0, 0, 0.375, 0.875]


def test_other_bodies_are_listed_apart(two_seeds):
  data = seeds.summarize(two_seeds, "scratch")
  assert set(data["runs"]) == {"frozen", "scratch"}
  assert data["others"]["ball"] == {"steps_to_50": [100_000, 200_000], "final_success": [1, 1]}
  text = seeds.markdown(data, "t")
  assert "| frozen | frozen | fresh | 100k / 200k | 0.33 / 1.00 | 200k | 100% / 50% | 1 | 1 " \
         "| no (1 evals below) |" in text
  assert "`ball` (another body, e.g. the source): steps to 50% 100k / 200k" in text


def test_mean_below_the_baseline_is_named(two_seeds):
  _run(two_seeds[0], "late", "damaged-ball", 0, (0, 0, 0, 0.5))
  _run(two_seeds[1], "late", "damaged-ball", 1, (0, 0, 0.5, 1))
  r = seeds.summarize(two_seeds, "scratch")["runs"]["late"]
  assert r["mean_below_baseline_mean_at"] == [200_000, 300_000]
  assert r["steps_to_50"] == [300_000, 200_000] and r["seeds_half_the_steps"] == 0
