"""Several devices and several processes for one run (`hrljax.run.devices`): on CPUs forced to
four devices (`--xla_force_host_platform_device_count`, in subprocesses), a run trains as on
one device, its checkpoints resume on one device and back, and two processes of two devices
each train it as one, killed and resumed; bad device counts and batches are one-line errors."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from hrljax.hrl.population import Population
from hrljax.run import checkpoint, devices, lock, loop, metrics, plots, rundir
from hrljax.run.errors import UserError

from tests.run.conftest import REFERENCE_UPDATES, tiny_config, tiny_flags

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STEPS_PER_UPDATE = 80
LEARNING_RATE = 3e-4


def _env(device_count: int, **extra: str) -> dict:
  """This environment for a child process of `device_count` CPU devices importing this tree."""
  flags = os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={device_count}"
  path = [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
  return dict(os.environ, XLA_FLAGS=flags.strip(), JAX_PLATFORMS="cpu",
              PYTHONPATH=os.pathsep.join(path), **extra)


def _train_cli(device_count: int, updates: int, run: str, *flags: str,
               env: dict | None = None) -> subprocess.CompletedProcess:
  argv = [sys.executable, "-m", "hrljax.train",
          *tiny_flags(total_steps=str(updates * STEPS_PER_UPDATE), run=run), *flags]
  return subprocess.run(argv, env=env or _env(device_count), cwd=ROOT, capture_output=True,
                        text=True, timeout=900)


def test_distributed_args_from_the_environment():
  assert devices.distributed_args({}) is None
  assert devices.distributed_args({"JAX_COORDINATOR_ADDRESS": "h0:1234", "JAX_NUM_PROCESSES": "2",
                                   "JAX_PROCESS_ID": "1"}) == {
      "coordinator_address": "h0:1234", "num_processes": 2, "process_id": 1}
  with pytest.raises(UserError, match="JAX_NUM_PROCESSES, JAX_PROCESS_ID are not set"):
    devices.distributed_args({"JAX_COORDINATOR_ADDRESS": "h0:1234"})
  with pytest.raises(UserError, match="JAX_PROCESS_ID must be an integer, got 'a'"):
    devices.distributed_args({"JAX_COORDINATOR_ADDRESS": "h0:1", "JAX_NUM_PROCESSES": "2",
                              "JAX_PROCESS_ID": "a"})
  with pytest.raises(UserError, match="JAX_PROCESS_ID=2 must be in 0..JAX_NUM_PROCESSES-1"):
    devices.distributed_args({"JAX_COORDINATOR_ADDRESS": "h0:1", "JAX_NUM_PROCESSES": "2",
                              "JAX_PROCESS_ID": "2"})


def test_one_device_is_no_placement():
  """On one device there is nothing to place: the loop takes today's path, no shardings."""
  assert jax.local_device_count() == 1
  assert devices.placement(None, 8, 1) is None
  assert devices.placement(1, 7, 3) is None
  with pytest.raises(UserError, match=r"--devices 2: this process has 1 CPU device \(1 to 1\)"):
    devices.placement(2, 8, 1)


def test_the_state_shardings_split_the_carry_by_env_and_replicate_the_rest():
  """`Placement.state` on a mesh of this process's one device: the carry's env states and
  decisions are split on their env axis 1, parameters, optimiser states and keys replicated;
  with `SHARD_MEMBERS` every member-indexed leaf is split on axis 0."""
  cfg = tiny_config()
  pop = Population(loop.compiled(cfg).trainer, 1)
  shape = jax.eval_shape(pop.init, jax.ShapeDtypeStruct((1, 2), np.uint32))
  mesh = jax.sharding.Mesh(np.array(jax.devices()), (devices.MESH_AXIS,))
  specs = lambda tree: {s.spec for s in jax.tree.leaves(tree)}
  split_envs = devices.Placement(mesh).state(shape)
  P = jax.sharding.PartitionSpec
  assert specs(split_envs.carry.env) == specs(split_envs.carry.decision) == {P(None, "devices")}
  assert specs((split_envs.hl, split_envs.ll, split_envs.rng, split_envs.carry.rng,
                split_envs.update)) == {P()}
  by_member = devices.Placement(mesh, devices.SHARD_MEMBERS).state(shape)
  assert specs((by_member.hl, by_member.ll, by_member.carry, by_member.rng)) == {P("devices")}
  assert by_member.update.spec == P()


@pytest.mark.parametrize("flags, message", [
    (["--num-envs", "10"], "error: --num-envs 10 does not split over 4 devices: give a multiple "
     "of 4, or --devices that divides 10"),
    (["--devices", "5"], "error: --devices 5: this process has 4 CPU devices (1 to 4)"),
    (["--seeds", "0", "1", "3", "--shard", "members"], "error: a population of 3 members does "
     "not split over 4 devices: give a multiple of 4 seeds, or --devices that divides 3, or "
     "--shard envs"),
])
def test_a_batch_or_count_that_does_not_fit_the_devices_is_a_one_line_error(tmp_path, flags,
                                                                             message):
  """Refused before anything is compiled or written: exit status 2, one line on stderr."""
  run = str(tmp_path / "run")
  done = _train_cli(4, 2, run, *flags)
  assert done.returncode == 2, done.stderr
  assert done.stderr.strip().splitlines() == [message]
  assert not os.path.exists(run)


SAVE_REPLICATED = """
import sys
import jax, jax.numpy as jnp, numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from hrljax.run import checkpoint
everywhere = NamedSharding(Mesh(np.array(jax.devices()), ("devices",)), PartitionSpec())
put = lambda x: jax.device_put(x, everywhere)
checkpoint.save(sys.argv[1], checkpoint.Checkpoint(
    hl=None, ll={"w": put(jnp.arange(6.0).reshape(2, 3))}, rng=put(jax.random.PRNGKey(3)),
    update=put(jnp.int32(7))))
"""


def test_a_checkpoint_of_arrays_replicated_over_four_devices_reads_on_one(tmp_path):
  """Saved as host copies: `restore` puts it on this process's device, and `leaves` (which has
  no target to restore into) reads it too, which an orbax save of the 4-device arrays, tied to
  their topology, would refuse."""
  subprocess.run([sys.executable, "-c", SAVE_REPLICATED, str(tmp_path)], env=_env(4),
                 check=True, capture_output=True)
  like = checkpoint.Checkpoint(hl=None, ll={"w": np.zeros((2, 3), np.float32)},
                               rng=jax.random.PRNGKey(0), update=np.int32(0))
  got = checkpoint.restore(str(tmp_path), like)
  np.testing.assert_array_equal(got.ll["w"], np.arange(6.0).reshape(2, 3))
  np.testing.assert_array_equal(got.rng, jax.random.PRNGKey(3))
  assert int(got.update) == 7 and got.ll["w"].devices() == {jax.devices()[0]}
  assert checkpoint.leaves(str(tmp_path))["['update']"] == 7


def _close(got: dict[str, np.ndarray], want: dict[str, np.ndarray], what: str) -> dict:
  """Asserts checkpoint leaves `got` match `want`: keys and update counter bitwise; networks
  within the bound of tests/hrl/test_population.py (none off by more than 3 learning rates,
  fewer than 1 in 10,000 entries by more than 1e-5, median below 1e-7); normalisers within
  rtol 1e-4 (measured: 1.9e-5 at most), Adam's moments within atol 2e-5 (measured: 6.8e-6 at
  most, at update 4). Returns the networks' measured differences."""
  assert got.keys() == want.keys()
  nets = []
  for name in want:
    a, b = np.asarray(got[name], np.float64), np.asarray(want[name], np.float64)
    if "rng" in name or "update" in name:
      np.testing.assert_array_equal(a, b, err_msg=f"{what}: {name}")
    elif "opt_state" in name:
      np.testing.assert_allclose(a, b, rtol=1e-4, atol=2e-5, err_msg=f"{what}: {name}")
    elif "nets" in name:
      nets.append(np.abs(a - b).ravel())
    else:
      np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6, err_msg=f"{what}: {name}")
  d = np.concatenate(nets)
  found = {"max": float(d.max()), "over_1e-5": int(np.sum(d > 1e-5)), "entries": d.size,
           "median": float(np.median(d)), "bitwise": float(np.mean(d == 0))}
  assert (d.max() < 3 * LEARNING_RATE and found["over_1e-5"] < 1e-4 * d.size
          and found["median"] < 1e-7), (what, found)
  return found


def _train_records(run: str) -> list[tuple[int, int]]:
  return sorted((r["update"], r["member"]) for r in metrics.read(run) if r["kind"] == "train")


def test_four_devices_train_as_one_and_their_checkpoints_move_between_counts(reference_run,
                                                                             tmp_path):
  """Updates 1-3 on four devices, 4 on one (resumed from the four-device checkpoint), 5 on
  four again: each checkpoint against the uninterrupted one-device reference's (the episodes
  restart at every checkpoint, so the segments train as one run). The rollout is split by env
  over the devices; XLA's kernels for 2 envs a device sum in another order than for 8, so the
  networks are close, not bitwise (see docs/devices.md for the figures measured)."""
  run = str(tmp_path / "run")
  done = _train_cli(4, 3, run)
  assert done.returncode == 0, done.stderr[-2000:]
  assert "on cpu x4 (envs split)" in done.stdout + done.stderr
  ref = lambda u: checkpoint.leaves(os.path.join(reference_run, rundir.CHECKPOINT_DIR), u)
  ckpts = os.path.join(run, rundir.CHECKPOINT_DIR)
  found = {3: _close(checkpoint.leaves(ckpts, 3), ref(3), "update 3 on 4 devices")}
  assert rundir.load_config(run) == tiny_config(total_steps=3 * STEPS_PER_UPDATE)
  loop.train(tiny_config(total_steps=4 * STEPS_PER_UPDATE), run, log=lambda *_: None)
  found[4] = _close(checkpoint.leaves(ckpts, 4), ref(4), "update 4 on 1 device")
  done = _train_cli(4, REFERENCE_UPDATES, run)
  assert done.returncode == 0, done.stderr[-2000:]
  assert "resuming" in done.stdout + done.stderr
  found[5] = _close(checkpoint.leaves(ckpts, 5), ref(5), "update 5 on 4 devices")
  assert _train_records(run) == [(u, 0) for u in range(1, REFERENCE_UPDATES + 1)]
  print(f"networks against one device, by update: {found}")


def _free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def _two_processes(run: str, updates: int) -> list[subprocess.Popen]:
  """Two `hrljax.train` processes of two CPU devices each on `run`, joined by
  `jax.distributed` through the documented variables (gloo collectives between them)."""
  address = f"127.0.0.1:{_free_port()}"
  procs = []
  for i in range(2):
    env = _env(2, JAX_COORDINATOR_ADDRESS=address, JAX_NUM_PROCESSES="2",
               JAX_PROCESS_ID=str(i))
    argv = [sys.executable, "-m", "hrljax.train",
            *tiny_flags(total_steps=str(updates * STEPS_PER_UPDATE), run=run)]
    procs.append(subprocess.Popen(argv, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True))
  return procs


def _ends(procs: list[subprocess.Popen], timeout: float = 600) -> list[str]:
  """Both processes' output once both have ended (killed after `timeout` s); asserts exit 0."""
  try:
    outs = [p.communicate(timeout=timeout)[0] for p in procs]
  finally:
    for p in procs:
      p.kill()
  assert [p.returncode for p in procs] == [0, 0], outs[0][-3000:] + outs[1][-3000:]
  return outs


def _kill_once_complete(procs: list[subprocess.Popen], ckpts: str, update: int,
                        timeout: float = 600) -> None:
  """Kills both processes (SIGKILL) once checkpoint `update` is complete (its digest written)."""
  digest = os.path.join(ckpts, str(update), checkpoint.DIGEST_FILE)
  end = time.time() + timeout
  try:
    while not os.path.isfile(digest):
      assert all(p.poll() is None for p in procs), [p.communicate()[0][-3000:] for p in procs]
      assert time.time() < end, f"no checkpoint {update} in {timeout} s"
      time.sleep(0.2)
  finally:
    for p in procs:
      p.kill()
      p.communicate()


def _records(run: str, kind: str) -> list[tuple[int, int]]:
  return sorted((r["update"], r["member"]) for r in metrics.read(run) if r["kind"] == kind)


def test_two_processes_train_one_run_killed_resumed_and_read_on_one_device(reference_run,
                                                                           tmp_path):
  """Two processes of two devices each train one run over the four (the envs split): killed
  (both, SIGKILL) once checkpoint 2 is complete, relaunched, they resume and end at update 4;
  process 0 alone wrote the run directory (each metrics record once, one config); every
  checkpoint reads on one process of one device, where the run then resumes to update 5. The
  checkpoints 4 and 5 against the uninterrupted one-device reference's, within the bounds the
  four local devices meet (`_close`; figures in docs/devices.md)."""
  run = str(tmp_path / "run")
  ckpts = os.path.join(run, rundir.CHECKPOINT_DIR)
  _kill_once_complete(_two_processes(run, 4), ckpts, 2)
  outs = _ends(_two_processes(run, 4))
  for out in outs:
    assert "on cpu x4 (envs split)" in out
    assert re.search(r"resuming \S+ at update [23]\b", out), out[-3000:]
  assert checkpoint.updates(ckpts) == [4, 3, 2]
  assert sorted(os.listdir(run)) == sorted([lock.LOCK_FILE, rundir.CONFIG_FILE,
                                            rundir.CHECKPOINT_DIR, metrics.METRICS_FILE,
                                            "tensorboard",
                                            plots.CURVE_FILE, rundir.SUMMARY_FILE])
  assert rundir.load_config(run) == tiny_config(total_steps=4 * STEPS_PER_UPDATE)
  assert _records(run, "train") == [(u, 0) for u in range(1, 5)]
  assert _records(run, "eval") == [(u, 0) for u in range(0, 5)]
  ref = lambda u: checkpoint.leaves(os.path.join(reference_run, rundir.CHECKPOINT_DIR), u)
  found = {4: _close(checkpoint.leaves(ckpts, 4), ref(4), "update 4 on 2 processes x 2")}
  loop.train(tiny_config(total_steps=REFERENCE_UPDATES * STEPS_PER_UPDATE), run,
             log=lambda *_: None)
  found[5] = _close(checkpoint.leaves(ckpts, 5), ref(5), "update 5 on 1 device")
  print(f"networks against one device, by update: {found}")
