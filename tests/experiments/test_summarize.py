"""Regenerating a summary keeps what was written by hand under it; the half-the-steps target
against a baseline that did and did not reach the level."""

from experiments.summarize import half_the_steps, within_half, write_markdown


def test_rewriting_a_summary_keeps_its_hand_written_sections(tmp_path):
  path = str(tmp_path / "study.md")
  write_markdown(path, "# study\n\n| a |\n|---|\n| 1 |")
  with open(path, "a") as f:
    f.write("\n## How it was run\n\n    python -m x --seed 1\n\nIt was weak.\n")
  write_markdown(path, "# study\n\n| a |\n|---|\n| 2 |\n")
  assert open(path).read() == ("# study\n\n| a |\n|---|\n| 2 |\n\n## How it was run\n\n"
                               "    python -m x --seed 1\n\nIt was weak.\n")


def test_a_new_summary_is_the_table_alone(tmp_path):
  path = str(tmp_path / "new.md")
  write_markdown(path, "# new\n\n| a |")
  assert open(path).read() == "# new\n\n| a |\n"


def test_half_the_steps_of_a_baseline_that_reached_the_level():
  assert within_half(150_000, 300_000, 1_000_000)
  assert not within_half(150_001, 300_000, 1_000_000)
  assert half_the_steps(200_000, 300_000, 1_000_000) == "no"


def test_half_the_steps_of_a_baseline_that_never_did_is_judged_on_its_budget():
  # Scratch never reached 50% in 12M: 3.28M is within half of whatever it would need; 10.65M
  # is not shown to be (scratch might reach it at 12.1M).
  assert within_half(3_280_000, None, 12_042_240)
  assert not within_half(10_650_000, None, 12_042_240)
  assert half_the_steps(3_280_000, None, 12_042_240) == (
      "yes (baseline never reached it in 12,042,240 steps)")
  assert half_the_steps(10_650_000, None, 12_042_240) == (
      "not shown (baseline never reached it in 12,042,240 steps)")
  assert not within_half(None, None, 12_042_240)
  assert half_the_steps(None, None, 12_042_240) == "no (never reached)"
