"""hrljax: hierarchical RL in one jitted training step on MJX (Xie et al., transfer of task goals)."""

from __future__ import annotations

import contextlib as _contextlib
import io as _io
import logging as _logging

# mujoco.mjx tries to import the optional Warp backend and prints a failure when it is absent;
# we run MJX's JAX implementation only, so that line is noise.
_logging.getLogger("mujoco.mjx").setLevel(_logging.ERROR)
_logging.getLogger("mujoco").setLevel(_logging.ERROR)
with _contextlib.redirect_stdout(_io.StringIO()):
  from mujoco import mjx as _mjx  # noqa: F401


def load_policy(run_dir: str, deterministic: bool = True, member: int = 0):
  """The trained agent (population member `member`) of a run directory; see
  `hrljax.policy.load_policy`."""
  from hrljax.policy import load_policy as _load
  return _load(run_dir, deterministic, member)
