"""One-line errors for the command-line entry points."""

from __future__ import annotations

import sys
from typing import Callable


class UserError(Exception):
  """A bad request: the message is shown as one line and the program exits with status 2."""


def cli(main: Callable[[list[str]], int | None], argv: list[str] | None = None) -> int:
  """Runs `main(argv)`, turning bad input (UserError, ValueError, FileNotFoundError) into
  'error: <message>' on stderr and exit status 2, and Ctrl-C into status 130."""
  args = sys.argv[1:] if argv is None else argv
  try:
    return main(args) or 0
  except (UserError, ValueError, FileNotFoundError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    return 130
