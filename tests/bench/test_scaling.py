"""The `--devices` rows of the benchmark: per-device env steps/s and scaling efficiency from
hand-made timings, and the flag's validation."""

import re

import pytest

from hrljax.bench import scaling
from hrljax.bench.config import BenchConfig
from hrljax.bench.report import Result
from hrljax.bench.timing import Timing


def _result(num_envs: int, steps_per_call: int, median_s: float) -> Result:
  return Result("c", num_envs, steps_per_call, 4, Timing(compile_s=1.0, times_s=(median_s,),
                                                         memory=None))


def test_per_device_rate_and_efficiency():
  """4 devices at 4096 envs (163,840 env steps a call in 0.5 s: 327,680/s, 81,920 a device)
  against one device at 1024 envs (40,960 in 0.25 s: 163,840/s): efficiency 0.5."""
  row = scaling.ScalingRow(devices=4, one=_result(1024, 40_960, 0.25),
                           many=_result(4096, 163_840, 0.5))
  assert row.per_device_steps_per_s == pytest.approx(81_920)
  assert row.efficiency == pytest.approx(0.5)
  assert "| 4 | 4096 | 163,840 | 327,680 | 81,920 | 0.500 |" in scaling.lines([row], "gpu")
  cpu = scaling.lines([row], "cpu")
  assert any("claim no speed" in line for line in cpu)
  assert scaling.to_json(row)["efficiency"] == pytest.approx(0.5)


def test_a_skipped_row_has_no_figures():
  skipped = Result("c", 8, 0, 4, skipped="failed: RuntimeError: x")
  row = scaling.ScalingRow(devices=2, one=skipped, many=skipped)
  assert row.per_device_steps_per_s is None and row.efficiency is None
  assert "| 2 | 8 | - | - | - | - |" in scaling.lines([row], "gpu")


@pytest.mark.parametrize("devices, message", [
    (-1, "devices must be >= 0 (0: off), got -1"),
    (3, "--devices 3 does not divide num_envs 64 96"),
])
def test_bad_device_counts_are_refused(devices, message):
  cfg = BenchConfig(num_envs=(64, 96), devices=devices).resolved("cpu")
  with pytest.raises(ValueError, match=re.escape(message)):
    cfg.validate()
