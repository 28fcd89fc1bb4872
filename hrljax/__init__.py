"""hrljax: hierarchical RL in one jitted training step on MJX (Xie et al., transfer of task goals)."""

from __future__ import annotations

import logging as _logging

# mujoco.mjx tries to import the optional Warp backend and logs a failure when it is absent;
# we run MJX's JAX implementation only, so that line is noise.
_logging.getLogger("mujoco.mjx").setLevel(_logging.ERROR)
_logging.getLogger("mujoco").setLevel(_logging.ERROR)
