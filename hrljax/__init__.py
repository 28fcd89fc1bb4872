"""hrljax: hierarchical RL in one jitted training step on MJX (Xie et al., transfer of task goals)."""

from __future__ import annotations

import logging as _logging

# mujoco.mjx tries to import the optional Warp backend and logs a failure when it is absent;
# we run MJX's JAX implementation only, so that line is noise.
_logging.getLogger("mujoco.mjx").setLevel(_logging.ERROR)
_logging.getLogger("mujoco").setLevel(_logging.ERROR)


def load_policy(run_dir: str, deterministic: bool = True):
  """The trained agent of a run directory; see `hrljax.policy.load_policy`."""
  from hrljax.policy import load_policy as _load
  return _load(run_dir, deterministic)
