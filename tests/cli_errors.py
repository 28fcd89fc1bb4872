"""The check every entry point's bad-input tests share."""

from __future__ import annotations

from typing import Callable

from hrljax.run.errors import cli


def one_line_error(main: Callable[[list[str]], int], argv: list[str], capsys) -> str:
  """Runs `main(argv)` through `cli` and asserts exit 2 with one `error: ` line on stderr and
  no traceback; returns that line (without its newline)."""
  assert cli(main, argv) == 2
  err = capsys.readouterr().err
  assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
  return err.strip()
