"""`hrljax.evaluate`: a run's members on the train, held-out and fresh layout pools."""

import json
import os

import pytest

from hrljax import evaluate
from hrljax.run import metrics
from hrljax.run.errors import cli

from tests.run.conftest import POPULATION_SEEDS


def test_wilson_interval_hand_values():
  """8 of 10: centre (p + z^2/2n) / (1 + z^2/n) = 0.7167, half-width 0.2266 (z = 1.96)."""
  assert evaluate.wilson_interval(8, 10) == pytest.approx((0.4902, 0.9433), abs=2e-4)
  assert evaluate.wilson_interval(0, 16) == pytest.approx((0.0, 0.1936), abs=2e-4)
  assert evaluate.wilson_interval(16, 16) == pytest.approx((0.8064, 1.0), abs=2e-4)


def test_aggregate_is_mean_min_max_over_members():
  rows = [{"member": 0, "success": 0.5, "return": 1.0, "seed": 0},
          {"member": 1, "success": 1.0, "return": 3.0, "seed": 3}]
  assert evaluate.aggregate(rows) == {"mean": {"success": 0.75, "return": 2.0},
                                      "min": {"success": 0.5, "return": 1.0},
                                      "max": {"success": 1.0, "return": 3.0}}


def test_a_later_record_keeps_the_pools_it_does_not_name(tmp_path):
  """Written through a temporary file and a rename; pools of the file not in the new record
  stay, those in it are replaced."""
  path = str(tmp_path / "evaluations" / "e.json")
  evaluate.write_json(path, {"update": 4, "pools": {"eval": {"a": 1}, "fresh": {"a": 2}}})
  evaluate.write_json(path, {"update": 4, "pools": {"fresh": {"a": 3}, "train": {"a": 4}}})
  with open(path) as f:
    assert json.load(f) == {"update": 4, "pools": {"eval": {"a": 1}, "fresh": {"a": 3},
                                                   "train": {"a": 4}}}
  assert os.listdir(tmp_path / "evaluations") == ["e.json"]


@pytest.mark.slow
def test_held_out_pool_replays_the_runs_last_evaluation_and_fresh_differs(population_source,
                                                                          capsys):
  """With the run's own episode count, each member's 'eval' pool line is the run's last
  evaluation (same keys, same layouts); the fresh pool's layouts give other episodes. The
  record goes under the run, named by update and episode count."""
  out = os.path.join(population_source, "evaluations", "update-00000002-episodes-2.json")
  assert not os.path.exists(out)
  assert cli(evaluate.main, ["--run", population_source, "--layouts", "eval", "fresh"]) == 0
  captured = capsys.readouterr()
  printed = captured.out.splitlines()
  assert f"wrote {out}" in captured.err
  assert len(printed) == 6 and printed[0].startswith(" eval  member 0 (seed 0)  success ")
  assert printed[2].startswith(" eval  population  success ")
  with open(out) as f:
    record = json.load(f)
  last = {r["member"]: r for r in metrics.read(population_source) if r["kind"] == "eval"
          and r["update"] == record["update"]}
  assert record["update"] == 2 and record["episodes"] == 2 and len(last) == 2
  pools = record["pools"]
  for i, seed in enumerate(POPULATION_SEEDS):
    row = pools["eval"]["members"][i]
    assert (row["member"], row["seed"], row["episodes"]) == (i, seed, 2)
    for name in ("return", "success", "length", "x_reached", "guide_per_block"):
      assert row[name] == pytest.approx(last[i][name], rel=1e-6, abs=1e-7), name
    assert row["successes"] == round(2 * row["success"])
    assert 0.0 <= row["success_ci95"][0] <= row["success"] <= row["success_ci95"][1] <= 1.0
  fresh, held_out = pools["fresh"]["members"], pools["eval"]["members"]
  assert any(f["return"] != h["return"] for f, h in zip(fresh, held_out))
  assert pools["eval"]["mean"]["return"] == pytest.approx(
      (held_out[0]["return"] + held_out[1]["return"]) / 2)
