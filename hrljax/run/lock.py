"""One process at a time in a run directory: an exclusive `flock` on `<run>/.lock`.

The kernel releases the lock when its holder's file closes, however the holder ends (a
`kill -9` included), so a killed run never leaves its directory locked; the file itself stays,
holding the last holder's pid for the refusal's message.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from typing import Iterator

from hrljax.run.errors import UserError

LOCK_FILE = ".lock"


def _holder(fd: int) -> str:
  """The pid written in the lock file (by its holder), as text."""
  pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
  return f"process {pid}" if pid.isdigit() else "another process"


@contextlib.contextmanager
def hold(run_dir: str) -> Iterator[None]:
  """Holds `run_dir`'s lock (creating its lock file) while the block runs.

  Raises:
    UserError: at once, naming the holder's pid, when another process holds it; or when the
      lock file cannot be written or locked.
  """
  path = os.path.join(run_dir, LOCK_FILE)
  try:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
  except OSError as e:
    raise UserError(f"cannot write to the run directory {run_dir}: {e.strerror}") from e
  try:
    try:
      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      raise UserError(f"{run_dir} is in use by {_holder(fd)}; wait for it to end (or stop it) "
                      f"before training there") from None
    except OSError as e:  # a file system without locks
      raise UserError(f"cannot lock the run directory {run_dir}: {e.strerror}") from e
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    yield
  finally:
    os.close(fd)
