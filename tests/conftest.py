"""Suite-wide settings.

- XLA's CPU backend compiles with optimisation level 0 and without its fusion emitters: the
  suite is dominated by compiling MJX programs that then run for a few steps, and this makes
  compiling about 3x faster (and running about 3x slower). Set XLA_FLAGS yourself to override.
- MuJoCo renders headless through EGL (MUJOCO_GL=egl) unless MUJOCO_GL is set.
- JAX's persistent compilation cache in `.pytest_cache/jax`, so a function compiled by one test
  (or by a CLI subprocess, which inherits $HRLJAX_JAX_CACHE) loads in seconds when another
  test builds the same program.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; read when mujoco is imported
os.environ.setdefault("XLA_FLAGS", "--xla_backend_optimization_level=0 "
                      "--xla_cpu_use_fusion_emitters=false")

from hrljax.run import cache

_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                    ".pytest_cache", "jax")
os.environ[cache.ENV_VAR] = _DIR
cache.enable(_DIR)
