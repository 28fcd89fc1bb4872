"""Suite-wide settings: JAX's persistent compilation cache in `.pytest_cache/jax`, so a
function compiled by one test (or by a CLI subprocess, which inherits $HRLJAX_JAX_CACHE) loads
in seconds when another test builds the same program."""

import os

from hrljax.run import cache

_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                    ".pytest_cache", "jax")
os.environ[cache.ENV_VAR] = _DIR
cache.enable(_DIR)
