"""The wheels a device call carries: every one but the viewers' and renderers', and the entry
points a device call runs import, and step the env, without those."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from experiments import device_wheels
from experiments.device_wheels import BLOCKED_MODULES, NOT_ON_DEVICE

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

WHEELS = ("blinker-1.9.0-py3-none-any.whl", "brax-0.14.2-py3-none-any.whl",
          "flask-3.1.3-py3-none-any.whl", "flask_cors-6.0.5-py3-none-any.whl",
          "glfw-2.11.1-py2.py3-none-manylinux_2_28_x86_64.whl",
          "itsdangerous-2.2.0-py3-none-any.whl", "mujoco-4.0.1-py3-none-any.whl",
          "mujoco_core-4.0.1-cp312-cp312-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
          "mujoco_mjx-3.17.0-py3-none-any.whl",
          "mujoco_studio-4.0.1-cp312-cp312-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
          "mujoco_studio_wasm-4.0.1-py3-none-any.whl", "pyopengl-4.0.0-py3-none-any.whl",
          "tensorboardx-2.6.5-py3-none-any.whl", "trimesh-5.2.5-py3-none-any.whl",
          "tyro-1.0.17-py3-none-any.whl",
          "websockets-17.4-cp312-cp312-manylinux1_x86_64.manylinux_2_28_x86_64."
          "manylinux_2_5_x86_64.whl")
"""The names `../shared/device/wheels.sh` downloaded on 2026-12-21 (some of them)."""


def test_the_device_keeps_physics_training_and_logging_wheels_only():
  assert device_wheels.device_wheels(list(WHEELS) + ["notes.txt"]) == [
      "brax-0.14.2-py3-none-any.whl", "mujoco-4.0.1-py3-none-any.whl",
      "mujoco_core-4.0.1-cp312-cp312-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl",
      "mujoco_mjx-3.17.0-py3-none-any.whl", "tensorboardx-2.6.5-py3-none-any.whl",
      "trimesh-5.2.5-py3-none-any.whl", "tyro-1.0.17-py3-none-any.whl"]
  assert {device_wheels.distribution(w) for w in WHEELS} >= set(NOT_ON_DEVICE)
  assert device_wheels.distribution("Flask_Cors-6.0.5-py3-none-any.whl") == "flask_cors"


def test_linking_makes_the_folder_exactly_the_device_wheels(tmp_path):
  src, dst = tmp_path / "whl", tmp_path / "dev"
  src.mkdir()
  dst.mkdir()
  for name in WHEELS:
    (src / name).write_bytes(name.encode())
  (dst / "pyopengl-3.0.0-py3-none-any.whl").write_bytes(b"stale")
  (dst / "brax-0.14.2-py3-none-any.whl").write_bytes(b"old copy")
  kept = device_wheels.link(str(src), str(dst))
  assert sorted(os.listdir(dst)) == kept and len(kept) == 7
  assert (dst / "brax-0.14.2-py3-none-any.whl").read_bytes() == b"brax-0.14.2-py3-none-any.whl"


def test_missing_wheels_are_a_one_line_error(tmp_path):
  r = subprocess.run([sys.executable, "-m", "experiments.device_wheels", "--src",
                      str(tmp_path / "none"), "--dst", str(tmp_path / "dev")],
                     cwd=ROOT, capture_output=True, text=True)
  assert r.returncode == 2 and r.stdout == ""
  assert r.stderr == (f"error: no wheels in {tmp_path / 'none'}: run "
                      "`bash ../shared/device/wheels.sh` first\n")
  assert not (tmp_path / "dev").exists()


BLOCKED_RUN = textwrap.dedent("""
    import importlib.abc, sys
    BLOCKED = {blocked!r}
    class Block(importlib.abc.MetaPathFinder):
      def find_spec(self, name, path=None, target=None):
        if any(name == m or name.startswith(m + ".") for m in BLOCKED):
          raise ImportError("blocked on the device: " + name)
    sys.meta_path.insert(0, Block())
    import jax, jax.numpy as jnp
    import hrljax.train, hrljax.transfer, hrljax.evaluate, hrljax.bench.cli
    import experiments.study, experiments.determinism, experiments.time_to_solve
    import brax.training.agents.ppo.train
    from hrljax.envs import make_env
    env = make_env("ball", arena="short")
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, jnp.zeros(env.action_size))
    loaded = sorted(m for m in sys.modules if any(m == b or m.startswith(b + ".") for b in BLOCKED))
    print("ok", bool(jnp.isfinite(state.reward)), loaded)
""")


def test_what_a_device_call_runs_needs_none_of_the_left_out_modules():
  code = BLOCKED_RUN.format(blocked=BLOCKED_MODULES)
  r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                     env={**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": ROOT})
  assert r.returncode == 0, r.stderr[-2000:]
  assert r.stdout.strip().splitlines()[-1] == "ok True []"
