"""JAX's persistent compilation cache for the entry points: compiling the training step takes
minutes on a CPU, and a cached executable loads in seconds on the next run of the same shapes.
The training functions' lowered modules (`hrljax.run.aot`, which also skip the trace) are kept
beside it, in `modules_dir()`."""

from __future__ import annotations

import os

import jax

ENV_VAR = "HRLJAX_JAX_CACHE"
DEFAULT_DIR = os.path.join(os.path.expanduser("~"), ".cache", "hrljax", "jax")


def enable(directory: str | None = None) -> str | None:
  """Turns the cache on in `directory` (default: $HRLJAX_JAX_CACHE, else ~/.cache/hrljax/jax;
  an empty $HRLJAX_JAX_CACHE turns it off). Returns the directory used, or None."""
  directory = directory if directory is not None else os.environ.get(ENV_VAR, DEFAULT_DIR)
  if not directory:
    return None
  os.makedirs(directory, exist_ok=True)
  jax.config.update("jax_compilation_cache_dir", directory)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
  return directory


AOT_SUBDIR = "aot"


def modules_dir() -> str | None:
  """Where `hrljax.run.aot` keeps lowered modules: `aot/` in the cache's directory (None while the
  cache is off)."""
  directory = jax.config.jax_compilation_cache_dir
  return os.path.join(directory, AOT_SUBDIR) if directory else None
