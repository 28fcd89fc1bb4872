"""Population rows of (c): the search for the largest population, bad flags, and P = 1 and 2
end to end (two real update compiles)."""

import json

import pytest

from hrljax.bench.cli import any_failed, main, search_population
from hrljax.bench.report import PopulationRow, PopulationSearch, Result
from hrljax.bench.timing import Timing


@pytest.mark.parametrize("flags, message", [
    (["--populations", "1", "0"], "error: populations must be positive, got 1 0\n"),
    (["--populations", "-5"], "error: populations must be positive, got -5\n"),
    (["--population-search", "-1"], "error: population_search must be >= 0 (0: off), got -1\n"),
    (["--parts", "a", "--populations", "1", "5"],
     "error: populations and population_search measure part c: add c to parts\n"),
])
def test_bad_population_flags_are_one_line_exit_2(capsys, flags, message):
  assert main(["--num-envs", "8"] + flags) == 2
  assert capsys.readouterr().err == message


def _fake_run(fits_up_to: int, tried: list):
  """`run(P)`: a row that ran for P <= `fits_up_to`, else one that failed out of memory."""
  def run(size):
    tried.append(size)
    if size > fits_up_to:
      return PopulationRow(size, Result("c", 64, 0, 5, skipped="failed: XlaRuntimeError: "
                                        "RESOURCE_EXHAUSTED: Out of memory"))
    return PopulationRow(size, Result("c", 64, size * 64 * 40, 5,
                                      Timing(compile_s=1.0, times_s=(1.0,), memory=None)))
  return run


def test_search_doubles_from_the_largest_that_ran_until_out_of_memory():
  tried = []
  *rows, outcome = search_population(_fake_run(fits_up_to=20, tried=tried), fitted=5, limit=64,
                                     num_envs=64)
  assert tried == [10, 20, 40] and [r.size for r in rows] == tried
  assert outcome == PopulationSearch(
      num_envs=64, largest=20, next_size=40, bytes_limit=None,  # CPU: no memory_stats()
      stopped="P = 40 failed: XlaRuntimeError: RESOURCE_EXHAUSTED: Out of memory")


def test_search_stops_at_its_limit_and_reports_a_first_failure():
  tried = []
  *rows, outcome = search_population(_fake_run(100, tried), fitted=0, limit=4, num_envs=64)
  assert tried == [1, 2, 4] and (outcome.largest, outcome.next_size) == (4, 8)
  assert outcome.stopped == "P = 8 is past the search's limit 4"
  *_, outcome = search_population(_fake_run(0, []), fitted=0, limit=4, num_envs=64)
  assert (outcome.largest, outcome.next_size) == (None, 1)


def test_only_the_failure_that_ends_a_search_is_no_failure_of_the_run():
  rows = [_fake_run(20, [])(p) for p in (1, 5, 40)]
  search = PopulationSearch(num_envs=64, largest=20, next_size=40, stopped="P = 40 failed: ...")
  assert not any_failed([], rows, [search]) and any_failed([], rows, [])
  assert any_failed([Result("a", 64, 0, 5, skipped="failed: ...")], rows[:2], [])


def test_populations_of_one_and_two_end_to_end(tmp_path, capsys):
  out = str(tmp_path / "bench")
  assert main(["--parts", "c", "--populations", "2", "1", "--num-envs", "8", "--reps", "2",
               "--out", out]) == 0
  data = json.load(open(out + ".json"))
  assert data["results"] == [] and data["ratios"] == [] and data["population_searches"] == []
  rows = data["populations"]
  assert [(r["members"], r["num_envs"]) for r in rows] == [(1, 8), (2, 8)]  # increasing P
  unroll = data["meta"]["config"]["train"]["unroll_length"]
  for r in rows:
    p = r["members"]
    assert r["env_steps_per_call"] == p * 8 * unroll and len(r["times_s"]) == 2
    assert r["env_steps_per_s"] == pytest.approx(r["env_steps_per_call"] / r["median_s"])
    assert r["env_steps_per_s_per_member"] == pytest.approx(r["env_steps_per_s"] / p)
    assert r["memory_bytes_per_member"] == pytest.approx(r["memory_bytes"]["total"] / p)
    assert r["compile_s"] > 0 and r["peak_bytes"] is None  # CPU: no memory_stats()
  one, two = rows
  assert two["memory_bytes"]["total"] > one["memory_bytes"]["total"]
  ratios = {q["metric"]: q for q in data["population_ratios"]}
  assert ratios["env_steps_per_s"]["value"] == pytest.approx(
      two["env_steps_per_s"] / one["env_steps_per_s"])
  assert ratios["compile_s"]["value"] == pytest.approx(two["compile_s"] / one["compile_s"])
  assert all(q["members"] == 2 and not q["applies"] for q in ratios.values())
  md = capsys.readouterr().out
  assert f"| 1 | 8 | {8 * unroll} |" in md and f"| 2 | 8 | {16 * unroll} |" in md
  assert "| 8 | env steps/s P=2 / P=1 |" in md and "(info: target is for P = 5) |" in md
  assert "| envs | part |" not in md  # no part but (c) ran, and (c) was the populations
