"""The report's ratios, JSON and markdown from hand-made numbers (nothing is timed)."""

import json

import pytest

from hrljax.bench import report
from hrljax.bench.report import Meta, Result
from hrljax.bench.timing import MemoryStats, Timing


def _result(part, num_envs, steps, seconds, **kw):
  return Result(part, num_envs, steps, 5, Timing(compile_s=2.0, times_s=(seconds,) * 3,
                                                 memory=None), **kw)


def _results():
  """At 4096 envs: floor 1000, (a) 800, (b) 720, (c) 400, (d) 500 env steps/s."""
  mem = MemoryStats(argument=3 * 2 ** 20, output=2 * 2 ** 20, alias=2 ** 20, temp=2 ** 20, code=0)
  a = Result("a", 4096, 1000, 5, Timing(compile_s=1.5, times_s=(1.0, 1.25, 9.0), memory=mem))
  return [_result("floor", 4096, 1000, 1.0), a, _result("b", 4096, 720, 1.0),
          _result("c", 4096, 800, 2.0, note="one update"), _result("d", 4096, 1000, 2.0),
          _result("a", 1024, 100, 1.0),
          Result("c", 1024, 40960, 5, skipped="hrljax.hrl.trainer is not importable yet")]


def _meta(backend="gpu", body="ant"):
  return Meta(date="2025-01-02T0304", backend=backend, device_kind="NVIDIA H100 80GB HBM3",
              device_count=1, versions={"jax": "0.11.0", "mujoco": "4.0.1"}, body=body,
              config={"bench": {"arena": "full", "reps": 3}}, notes=("what is timed",))


def test_result_throughput():
  a = _results()[1]
  assert a.timing.median_s == 1.25
  assert a.env_steps_per_s == pytest.approx(800.0)
  assert a.physics_steps_per_s == pytest.approx(4000.0)
  assert a.timing.memory.total == 5 * 2 ** 20


def test_ratios_and_targets():
  ratios = {r.target.name: r for r in report.compute_ratios(_results(), "gpu", "ant-1leg")}
  assert set(ratios) == {"b/a", "c/a", "c/d", "a/floor"}  # 1024 envs lacks the pairs
  assert ratios["b/a"].value == pytest.approx(0.9) and ratios["b/a"].passed
  assert ratios["c/a"].value == pytest.approx(0.5) and not ratios["c/a"].passed
  assert ratios["c/d"].value == pytest.approx(0.8) and not ratios["c/d"].passed
  assert ratios["a/floor"].value == pytest.approx(0.8) and ratios["a/floor"].passed
  assert all(r.applies and r.num_envs == 4096 for r in ratios.values())
  assert not any(r.applies for r in report.compute_ratios(_results(), "cpu", "ant"))
  ball = {r.target.name: r.applies for r in report.compute_ratios(_results(), "gpu", "ball")}
  assert ball == {"b/a": True, "c/a": True, "c/d": True, "a/floor": False}


def test_write_json_and_markdown(tmp_path):
  json_path, md_path = report.write(str(tmp_path / "out" / "bench.json"), _meta(), _results())
  assert json_path == str(tmp_path / "out" / "bench.json")
  data = json.loads(open(json_path).read())
  assert data["meta"]["device_kind"] == "NVIDIA H100 80GB HBM3"
  assert data["meta"]["versions"]["mujoco"] == "4.0.1"
  a = data["results"][1]
  assert a["part"] == "a" and a["env_steps_per_s"] == pytest.approx(800.0)
  assert a["physics_steps_per_s"] == pytest.approx(4000.0)
  assert a["times_s"] == [1.0, 1.25, 9.0] and a["compile_s"] == 1.5
  assert a["memory_bytes"]["total"] == 5 * 2 ** 20
  assert data["results"][-1]["skipped"].startswith("hrljax.hrl.trainer")
  assert data["results"][-1]["env_steps_per_s"] is None
  ratios = {r["name"]: r for r in data["ratios"]}
  assert ratios["c/d"] == dict(name="c/d", num_envs=4096, value=pytest.approx(0.8), minimum=1.0,
                               passed=False, applies=True)

  md = open(md_path).read()
  assert md.startswith("# hrljax benchmark: ant on NVIDIA H100 80GB HBM3 (gpu)")
  assert "| 4096 | (a) walls corridor physics | 800 | 4,000 | 1.25 | 1000 | 1.5 | 5 |" in md
  assert "| 4096 | (b)/(a) | 0.90 | >= 0.9 | PASS |" in md
  assert "| 4096 | (c)/(d) | 0.80 | >= 1 | MISS |" in md
  assert "| 4096 | floor/(a) |" not in md and "| 4096 | (a)/floor | 0.80 | >= 0.8 | PASS |" in md
  assert "skipped: hrljax.hrl.trainer is not importable yet" in md
  assert "- what is timed" in md and "one update" in md


def test_targets_off_gpu_are_information():
  md = report.markdown(_meta("cpu"), _results())
  assert "PASS (info: target is for one GPU at >= 4096 envs)" in md


def test_default_prefix():
  assert report.default_prefix("ant-3legs", "NVIDIA H100 80GB HBM3", "2025-01-02T0304") == (
      "results/bench-ant-3legs-nvidia-h100-80gb-hbm3-2025-01-02t0304")


def test_floor_target_is_information_for_the_ball():
  md = report.markdown(_meta("gpu", body="ball"), _results())
  assert "| 4096 | (a)/floor | 0.80 | >= 0.8 | PASS (info: target is for ant bodies) |" in md
  assert "| 4096 | (b)/(a) | 0.90 | >= 0.9 | PASS |" in md


def _population(size, seconds, compile_s, peak_mib=None):
  """(c) for P = `size` members of 2048 envs x 40 steps; XLA memory 2 MiB per member."""
  mib = size * 2 ** 20
  mem = MemoryStats(argument=mib, output=mib, alias=mib, temp=mib, code=0)
  timing = Timing(compile_s=compile_s, times_s=(seconds,) * 3, memory=mem)
  return report.PopulationRow(size, Result("c", 2048, size * 2048 * 40, 5, timing),
                              peak_bytes=None if peak_mib is None else peak_mib * 2 ** 20)


def _populations():
  """P = 1, 2, 5 in 1, 1.25, 2 s per call (81,920, 131,072, 204,800 env steps/s), compiled in
  10, 11, 14 s, peaks of 3 MiB per member; P = 10 out of memory."""
  oom = "failed: XlaRuntimeError: RESOURCE_EXHAUSTED: Out of memory"
  return [_population(5, 2.0, 14.0, 15), _population(1, 1.0, 10.0, 3),
          _population(2, 1.25, 11.0, 6), report.PopulationRow(10, Result("c", 2048, 0, 5,
                                                                         skipped=oom))]


def test_population_throughput_per_member_and_memory():
  five = _populations()[0]
  assert five.result.env_steps_per_s == pytest.approx(5 * 2048 * 40 / 2.0)
  assert five.per_member_steps_per_s == pytest.approx(2048 * 40 / 2.0)
  assert five.memory_per_member == 2 * 2 ** 20 and five.peak_per_member == 3 * 2 ** 20
  oom = _populations()[-1]
  assert (oom.per_member_steps_per_s, oom.memory_per_member, oom.peak_per_member) == (None,) * 3


def test_population_ratios_over_one_member():
  ratios = {(r.size, r.target.metric): r for r in report.population_ratios(_populations(), "gpu")}
  assert set(ratios) == {(2, "env_steps_per_s"), (2, "compile_s"), (5, "env_steps_per_s"),
                         (5, "compile_s")}  # P = 10 did not run
  steps, compile_s = ratios[(5, "env_steps_per_s")], ratios[(5, "compile_s")]
  assert steps.value == pytest.approx(2.5) and steps.passed and not steps.info_only
  assert compile_s.value == pytest.approx(1.4) and not compile_s.passed
  assert ratios[(2, "env_steps_per_s")].value == pytest.approx(1.6)
  assert ratios[(2, "compile_s")].info_only == "target is for P = 5"
  cpu = report.population_ratios(_populations(), "cpu")
  assert {r.info_only for r in cpu if r.size == 5} == {"target is for one GPU"}
  assert report.population_ratios(_populations()[:1], "gpu") == []  # no P = 1 to divide by


def test_population_tables_json_and_search(tmp_path):
  search = report.PopulationSearch(num_envs=2048, largest=5, next_size=10,
                                   stopped=f"P = 10 {_populations()[-1].result.skipped}",
                                   bytes_limit=60 * 2 ** 30)
  json_path, md_path = report.write(str(tmp_path / "bench"), _meta(), _results(),
                                    _populations(), [search])
  md = open(md_path).read()
  assert "| 4096 | (b)/(a) | 0.90 | >= 0.9 | PASS |" in md  # the parts' tables stay
  assert "| 1 | 2048 | 81920 | 1 | 81,920 | 81,920 | 10 | 2 | 3 | 3 |" in md
  assert "| 5 | 2048 | 409600 | 2 | 204,800 | 40,960 | 14 | 2 | 15 | 3 |" in md
  assert md.index("| 1 | 2048 |") < md.index("| 2 | 2048 |") < md.index("| 5 | 2048 |")
  assert "| 10 | 2048 | skipped: failed: XlaRuntimeError: RESOURCE_EXHAUSTED" in md
  assert "| 2048 | env steps/s P=5 / P=1 | 2.50 | >= 2.5 | PASS |" in md
  assert "| 2048 | compile s P=5 / P=1 | 1.40 | <= 1.3 | MISS |" in md
  assert "| 2048 | compile s P=2 / P=1 | 1.10 | <= 1.3 | PASS (info: target is for P = 5) |" in md
  assert ("Largest population at E = 2048: P = 5 (10,240 envs) ran; then P = 10 failed: "
          "XlaRuntimeError: RESOURCE_EXHAUSTED: Out of memory; jax may use 61,440 MiB.") in md
  data = json.load(open(json_path))
  five = data["populations"][0]
  assert (five["members"], five["num_envs"], five["env_steps_per_call"]) == (5, 2048, 409600)
  assert five["env_steps_per_s_per_member"] == pytest.approx(40960.0)
  assert five["peak_bytes_per_member"] == 3 * 2 ** 20 and five["memory_bytes_per_member"] == 2 ** 21
  assert {(q["members"], q["metric"], q["passed"]) for q in data["population_ratios"]} == {
      (2, "env_steps_per_s", False), (2, "compile_s", True), (5, "env_steps_per_s", True),
      (5, "compile_s", False)}
  assert data["population_searches"] == [dict(num_envs=2048, largest=5, next_size=10,
                                              stopped=search.stopped, bytes_limit=60 * 2 ** 30)]
  assert json.load(open(report.write(str(tmp_path / "plain"), _meta(), _results())[0]))[
      "populations"] == []
