"""Regenerating a summary keeps what was written by hand under it."""

from experiments.summarize import write_markdown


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
