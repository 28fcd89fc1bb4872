"""The run directory's lock: one holder at a time, the refusal naming it, free once released
(a killed holder's lock is released by the kernel: tests/run/test_faults.py)."""

import os

import pytest

from hrljax.run import lock
from hrljax.run.errors import UserError


def test_one_holder_at_a_time(tmp_path):
  with lock.hold(str(tmp_path)):
    assert (tmp_path / lock.LOCK_FILE).read_text() == f"{os.getpid()}\n"
    with pytest.raises(UserError, match=f"^{tmp_path} is in use by process {os.getpid()}; "):
      with lock.hold(str(tmp_path)):
        pass
  with lock.hold(str(tmp_path)):
    pass


def test_an_unwritable_directory_is_one_line(tmp_path):
  (tmp_path / "file").write_text("")
  with pytest.raises(UserError, match="cannot write to the run directory .*/file: "):
    with lock.hold(str(tmp_path / "file")):
      pass
