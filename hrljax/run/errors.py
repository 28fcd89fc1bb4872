"""One-line errors for the command-line entry points."""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import sys
from typing import Callable, NoReturn, TypeVar

T = TypeVar("T")


class UserError(Exception):
  """A bad request: the message is shown as one line and the program exits with status 2."""


class RunFailed(Exception):
  """A run that cannot go on (its updates keep turning non-finite): the message is shown as one
  line and the program exits with status 1."""


def cli(main: Callable[[list[str]], int | None], argv: list[str] | None = None) -> int:
  """Runs `main(argv)`, turning bad input (UserError, ValueError, FileNotFoundError) into
  'error: <message>' on stderr and exit status 2, a failed run (RunFailed) into the same line
  and status 1, and Ctrl-C into status 130."""
  args = sys.argv[1:] if argv is None else argv
  try:
    return main(args) or 0
  except (UserError, ValueError, FileNotFoundError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  except RunFailed as e:
    print(f"error: {e}", file=sys.stderr)
    return 1
  except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    return 130


def check_writable_dir(path: str, what: str) -> None:
  """Refuses, creating nothing, a directory `path` (`what` names it in the message) that is a
  file or could not be created or written: its nearest existing ancestor must be a writable
  directory.

  Raises:
    UserError: naming `path` and the reason.
  """
  if os.path.exists(path) and not os.path.isdir(path):
    raise UserError(f"{what} {path} is a file, not a directory")
  ancestor = os.path.abspath(path)
  while not os.path.exists(ancestor):
    ancestor = os.path.dirname(ancestor)
  if not os.path.isdir(ancestor):
    raise UserError(f"cannot create {what} {path}: {ancestor} is a file")
  if not os.access(ancestor, os.W_OK | os.X_OK):
    raise UserError(f"cannot write {what} {path}: {ancestor} is not writable")


class ArgumentParser(argparse.ArgumentParser):
  """`argparse.ArgumentParser` whose errors (unknown flag, bad value) raise UserError with
  argparse's message, instead of printing the usage and exiting."""

  def error(self, message: str) -> NoReturn:
    raise UserError(f"{message} (see {self.prog} --help)")


_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_EDGES = "│|╭╮╰╯"


def boxed_message(text: str) -> str:
  """The message of a tyro error box as one line. The box is a title, the message and a help
  hint ('For full helptext, ...'), with rules between them, drawn in box characters (the title
  in the top border) or, on a stream that is not UTF-8, in plain dashes; the message's lines
  are joined."""
  title, parts = None, []
  for line in _ANSI.sub("", text).splitlines():
    inner = line.strip().strip(_EDGES).strip()
    if inner.startswith("For full helptext"):
      break
    words = inner.strip("─").strip()
    if not words or set(words) <= {"─", "-"}:
      continue
    if title is None:
      title = words
    else:
      parts.append(words)
  return " ".join(" ".join(parts or [title or "bad command-line flags"]).split())


def parse_flags(parse: Callable[[], T]) -> T:
  """`parse()` (a `tyro.cli` call), its errors raised as one-line UserErrors: tyro prints an
  error as a box on stderr and exits with status 2; what else it prints (help, warnings)
  passes through.

  Raises:
    UserError: with the box's message, on bad flags.
  """
  captured = io.StringIO()
  try:
    with contextlib.redirect_stderr(captured):
      parsed = parse()
  except SystemExit as e:
    if e.code not in (0, None):
      raise UserError(boxed_message(captured.getvalue()) + " (see --help)") from None
    sys.stderr.write(captured.getvalue())
    raise
  sys.stderr.write(captured.getvalue())
  return parsed
