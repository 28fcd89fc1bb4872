"""The wheels a GPU call needs, apart from those only MuJoCo's viewers and renderers need.

    python -m experiments.device_wheels [--src .whl] [--dst .whl-device]

`../shared/device/wheels.sh` downloads into `.whl/` everything `mujoco` declares, 33 MB, and
every device call's working tree (tracked files, 46.5 MB on 2026-12-23, plus what it carries)
may hold 64 MiB: with `.whl/` carried nothing fits, and with 18 MB of device wheels a results
page of more than 3 MB would have stopped the next call. Training,
evaluation, studies and the bench import none of `NOT_ON_DEVICE` (MuJoCo Studio, its web build,
the OpenGL and GLFW bindings of the interactive viewer and its web server:
`tests/experiments/test_device_wheels.py` imports them all, and steps the env, with those
modules blocked), so this links the rest into `--dst`, to carry instead of `.whl/`; two of them
go there without folders no device call reads (`STRIPPED`): about 11 MB in all instead of 18.
`pip install --no-deps` does not ask for what `mujoco`'s metadata lists.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import zipfile

from hrljax.run.errors import ArgumentParser, UserError, cli

NOT_ON_DEVICE = ("mujoco_studio", "mujoco_studio_wasm", "pyopengl", "glfw", "flask",
                 "flask_cors", "websockets", "blinker", "itsdangerous")
"""Distributions (wheel file names' first field, lower case) that a device call leaves out."""

BLOCKED_MODULES = ("mujoco.studio", "mujoco._render_filament", "mujoco_studio_wasm", "OpenGL",
                   "glfw", "flask", "flask_cors", "websockets", "blinker", "itsdangerous")
"""The modules those distributions install (what the test blocks)."""


STRIPPED = {"mujoco_mjx": "mujoco/mjx/test_data/", "mujoco_core": "mujoco/doc/"}
"""Distribution -> the folder its device wheel goes without: MJX's test models (6.5 MB of its
7.3 MB wheel) and MuJoCo's documentation sources (0.7 MB). Nothing a device call runs opens a
file under them (`tests/experiments/test_device_wheels.py` steps the env with an audit hook)."""


def distribution(wheel: str) -> str:
  """A wheel file's distribution name, normalised as in its file name ('mujoco_studio')."""
  return re.sub(r"[-_.]+", "_", os.path.basename(wheel).split("-")[0]).lower()


def device_wheels(names: list[str]) -> list[str]:
  """The wheel file names of `names` that a device call installs, in order."""
  return [n for n in sorted(names) if n.endswith(".whl") and distribution(n) not in NOT_ON_DEVICE]


def strip(src: str, dst: str, folder: str) -> None:
  """Writes the wheel `src` to `dst` without its members under `folder` (a zip path ending in
  '/') and without their lines in the wheel's RECORD, atomically."""
  prefix = folder.encode()
  fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(dst)), suffix=".part")
  os.close(fd)
  try:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
      for info in zin.infolist():
        if info.filename.startswith(folder):
          continue
        data = zin.read(info)
        if info.filename.endswith(".dist-info/RECORD"):
          data = b"".join(line for line in data.splitlines(keepends=True)
                          if not line.startswith(prefix))
        zout.writestr(info, data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, dst)
  except BaseException:
    os.remove(tmp)
    raise


def link(src: str, dst: str) -> list[str]:
  """Makes `dst` hold exactly the device wheels of `src` (hard links where the file system
  allows, else copies; the `STRIPPED` ones rewritten without their folder); returns their
  names."""
  if not os.path.isdir(src):
    raise UserError(f"no wheels in {src}: run `bash ../shared/device/wheels.sh` first")
  keep = device_wheels(os.listdir(src))
  if not any(distribution(n) == "mujoco" for n in keep):
    raise UserError(f"{src} has no mujoco wheel: run `bash ../shared/device/wheels.sh` first")
  os.makedirs(dst, exist_ok=True)
  for name in os.listdir(dst):
    if name not in keep:
      os.remove(os.path.join(dst, name))
  for name in keep:
    target = os.path.join(dst, name)
    if os.path.exists(target):
      os.remove(target)
    if distribution(name) in STRIPPED:
      strip(os.path.join(src, name), target, STRIPPED[distribution(name)])
      continue
    try:
      os.link(os.path.join(src, name), target)
    except OSError:
      shutil.copy2(os.path.join(src, name), target)
  return keep


def _mib(folder: str, names: list[str]) -> float:
  return sum(os.path.getsize(os.path.join(folder, n)) for n in names) / 2**20


def main(argv: list[str]) -> int:
  p = ArgumentParser(prog="python -m experiments.device_wheels", description=__doc__.split("\n")[0])
  p.add_argument("--src", default=".whl", help="the downloaded wheels (default .whl)")
  p.add_argument("--dst", default=".whl-device", help="the wheels to carry (default .whl-device)")
  args = p.parse_args(argv)
  keep = link(args.src, args.dst)
  left = sorted(set(os.listdir(args.src)) - set(keep))
  print(f"{args.dst}: {len(keep)} wheels, {_mib(args.dst, keep):.1f} MiB "
        f"(left out {len(left)}, {_mib(args.src, left):.1f} MiB: {' '.join(left) or 'none'})")
  return 0


if __name__ == "__main__":
  raise SystemExit(cli(main))
