"""Suite-wide settings.

- XLA's CPU backend compiles with optimisation level 0 and without its fusion emitters: the
  suite is dominated by compiling MJX programs that then run for a few steps, and this makes
  compiling about 3x faster (and running about 3x slower). Set XLA_FLAGS yourself to override.
- MuJoCo renders headless through EGL (MUJOCO_GL=egl) unless MUJOCO_GL is set.
- JAX's persistent compilation cache in `.pytest_cache/jax`, so a function compiled by one test
  (or by a CLI subprocess, which inherits $HRLJAX_JAX_CACHE) loads in seconds when another
  test builds the same program.
- Tests that compile a training step, a walker's MJX rollout or a renderer are marked `slow`
  (`SLOW_MODULES`, `SLOW_TESTS`); `make test-fast` runs the others.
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

SLOW_MODULES = (
    "tests/run/test_agents.py", "tests/run/test_loop.py", "tests/run/test_transfer.py",
    "tests/run/test_checkpoint.py", "tests/run/test_faults.py", "tests/hrl/test_freeze.py",
    "tests/hrl/test_population.py", "tests/hrl/test_nonfinite.py",
    "tests/hrl/test_rollout.py", "tests/hrl/test_learning.py", "tests/envs/test_colliders.py",
    "tests/envs/test_substeps.py", "tests/experiments/test_paths.py",
    "tests/experiments/test_substeps_ab.py", "tests/bench/test_brax_peer.py",
    "tests/test_render.py")
"""Modules whose tests compile a training step, a walker's MJX rollout or a renderer."""

SLOW_TESTS = (
    "tests/experiments/test_device_wheels.py::test_what_a_device_call_runs_needs_none_of_the_"
    "left_out_modules",
    "tests/envs/test_corridor.py::test_reset_and_step_shapes_and_dtypes",
    "tests/envs/test_corridor.py::test_start_without_forward_observes_as_with_it",
    "tests/envs/test_corridor.py::test_step_equals_advance_then_reset_done",
    "tests/envs/test_corridor.py::test_train_and_eval_pools_never_coincide",
    "tests/envs/test_corridor.py::test_no_nan_over_random_rollout",
    "tests/envs/test_minimap.py::test_minimap_sweep_over_the_course",
    "tests/envs/test_rays.py::test_caster_matches_mjx_ray",
    "tests/envs/test_rays.py::test_rays_match_c_mujoco",
    "tests/bench/test_cli.py::test_floor_part_end_to_end",
    "tests/bench/test_population_rows.py::test_populations_of_one_and_two_end_to_end",
    "tests/experiments/test_study.py::test_a_tiny_study_end_to_end",
    "tests/run/test_aot.py::test_the_training_step_from_its_module_computes_what_jax_jit_"
    "computes",
    "tests/run/test_aot.py::test_a_second_training_run_reads_every_module_and_trains_the_same",
    "tests/run/test_devices.py::test_four_devices_train_as_one_and_their_checkpoints_move_"
    "between_counts")
"""Single tests of that kind in otherwise quick modules (parametrized ones by their name)."""

MULTIHOST_TESTS = (
    "tests/run/test_devices.py::test_two_processes_train_one_run_killed_resumed_and_read_on_"
    "one_device",)
"""Tests of several processes: each process compiles every jitted function itself (the compile
cache serves process 0 only), 8-11 min on the 2-core CPU, so `make test` leaves them out and
`make test-multihost` runs them."""


def pytest_collection_modifyitems(config, items):
  """Marks `slow` the tests above (`make test-fast`, `-m "not slow"`, leaves them out) and
  `multihost` the tests of several processes (`make test`, `-m "not multihost"`, too)."""
  import pytest
  for item in items:
    module, _, name = item.nodeid.partition("::")
    test = f"{module}::{name.split('[')[0]}"
    if module in SLOW_MODULES or test in SLOW_TESTS:
      item.add_marker(pytest.mark.slow)
    if test in MULTIHOST_TESTS:
      item.add_marker(pytest.mark.slow)
      item.add_marker(pytest.mark.multihost)
