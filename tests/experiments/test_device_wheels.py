"""The wheels a device call carries: every one but the viewers' and renderers', and the entry
points a device call runs import, and step the env, without those."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import zipfile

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


MJX = "mujoco_mjx-3.17.0-py3-none-any.whl"
CORE = "mujoco_core-4.0.1-cp312-cp312-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl"


def _wheel(path, members: dict[str, bytes]) -> None:
  with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
    for name, data in members.items():
      z.writestr(name, data)


MJX_MEMBERS = {
    "mujoco/mjx/__init__.py": b"from mujoco.mjx._src import io\n",
    "mujoco/mjx/_src/io.py": b"x = 1\n",
    "mujoco/mjx/test_data/humanoid/humanoid.xml": b"<mujoco/>" * 100,
    "mujoco/mjx/test_data/ray.xml": b"<mujoco/>",
    "mujoco/mjx/test_data_notes.txt": b"kept: not under the folder",
    "mujoco_mjx-3.17.0.dist-info/RECORD": (
        b"mujoco/mjx/__init__.py,sha256=a,30\nmujoco/mjx/_src/io.py,sha256=b,6\n"
        b"mujoco/mjx/test_data/humanoid/humanoid.xml,sha256=c,900\n"
        b"mujoco/mjx/test_data/ray.xml,sha256=d,9\nmujoco/mjx/test_data_notes.txt,sha256=e,26\n"
        b"mujoco_mjx-3.17.0.dist-info/RECORD,,\n")}
"""A small MJX wheel: code, two test models, a file whose name only starts like the folder."""


def test_linking_makes_the_folder_exactly_the_device_wheels(tmp_path):
  """Links the device wheels, drops stale ones, and writes MJX's and MuJoCo's wheels without
  the `STRIPPED` folders: every other member byte for byte, RECORD without their lines."""
  src, dst = tmp_path / "whl", tmp_path / "dev"
  src.mkdir()
  dst.mkdir()
  for name in WHEELS:
    (src / name).write_bytes(name.encode())
  _wheel(src / MJX, MJX_MEMBERS)
  _wheel(src / CORE, {"mujoco/libmujoco.so": b"\x7fELF", "mujoco/doc/index.rst": b"docs"})
  (dst / "pyopengl-3.0.0-py3-none-any.whl").write_bytes(b"stale")
  (dst / "brax-0.14.2-py3-none-any.whl").write_bytes(b"old copy")
  (dst / MJX).write_bytes(b"old copy")
  kept = device_wheels.link(str(src), str(dst))
  assert sorted(os.listdir(dst)) == kept and len(kept) == 7
  assert (dst / "brax-0.14.2-py3-none-any.whl").read_bytes() == b"brax-0.14.2-py3-none-any.whl"
  with zipfile.ZipFile(dst / MJX) as z:
    assert z.namelist() == ["mujoco/mjx/__init__.py", "mujoco/mjx/_src/io.py",
                            "mujoco/mjx/test_data_notes.txt", "mujoco_mjx-3.17.0.dist-info/RECORD"]
    assert all(z.read(n) == MJX_MEMBERS[n] for n in z.namelist()[:3])
    assert z.read("mujoco_mjx-3.17.0.dist-info/RECORD") == (
        b"mujoco/mjx/__init__.py,sha256=a,30\nmujoco/mjx/_src/io.py,sha256=b,6\n"
        b"mujoco/mjx/test_data_notes.txt,sha256=e,26\nmujoco_mjx-3.17.0.dist-info/RECORD,,\n")
  with zipfile.ZipFile(dst / CORE) as z:
    assert z.namelist() == ["mujoco/libmujoco.so"]
  assert not [n for n in os.listdir(dst) if n.endswith(".part")]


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
    OPENED = []
    def audit(event, args):
      if event == "open" and isinstance(args[0], str) and any(
          f in args[0].replace(chr(92), "/") for f in {stripped!r}):
        OPENED.append(args[0])
    sys.addaudithook(audit)
    import jax, jax.numpy as jnp
    import hrljax.train, hrljax.transfer, hrljax.evaluate, hrljax.bench.cli
    import experiments.study, experiments.determinism, experiments.time_to_solve
    import brax.training.agents.ppo.train
    from hrljax.envs import make_env
    env = make_env("ball", arena="short")
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    state = jax.jit(env.step)(state, jnp.zeros(env.action_size))
    loaded = sorted(m for m in sys.modules if any(m == b or m.startswith(b + ".") for b in BLOCKED))
    import mujoco
    assert mujoco.__file__.startswith({shadow!r}), mujoco.__file__
    print("ok", bool(jnp.isfinite(state.reward)), loaded, OPENED)
""")


def _shadow(site: str, out: str, left_out: tuple[str, ...], rel: str = "") -> None:
  """Mirrors `site/rel` into `out/rel` with symlinks, without the `left_out` folders (paths
  relative to `site`, ending in '/'): a directory above one of them is made, not linked."""
  os.makedirs(os.path.join(out, rel), exist_ok=True)
  for name in os.listdir(os.path.join(site, rel)):
    path = f"{rel}{name}/"
    if path in left_out:
      continue
    if any(f.startswith(path) for f in left_out):
      _shadow(site, out, left_out, path)
    else:
      os.symlink(os.path.join(site, rel, name), os.path.join(out, rel, name))


def test_what_a_device_call_runs_needs_none_of_the_left_out_modules(tmp_path):
  """The entry points import, and the env steps, with the left-out distributions' modules
  blocked and the `mujoco` package seen without the `STRIPPED` folders (a symlinked copy first
  on the path), no file under them opened."""
  import mujoco
  site = os.path.dirname(os.path.dirname(mujoco.__file__))
  left_out = tuple(device_wheels.STRIPPED.values())
  assert all(os.path.isdir(os.path.join(site, f)) for f in left_out)
  _shadow(site, str(tmp_path), left_out, "mujoco/")
  code = BLOCKED_RUN.format(blocked=BLOCKED_MODULES, stripped=left_out, shadow=str(tmp_path))
  r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                     env={**os.environ, "JAX_PLATFORMS": "cpu",
                          "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"})
  assert r.returncode == 0, r.stderr[-2000:]
  assert r.stdout.strip().splitlines()[-1] == "ok True [] []"
