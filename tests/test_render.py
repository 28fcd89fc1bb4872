"""`python -m hrljax.render`: the picture and video of a random rollout and of a (fake) trained
agent's, with its subgoal arrow; the one-line exit on bad input.

The renders share one compiled env step (`hrljax.render.simulator` is cached): the short arena,
ball, at 160x120 pixels.
"""

import os

# Read when mujoco is first imported; `make test` sets it for the whole session.
os.environ.setdefault("MUJOCO_GL", "egl")

import subprocess
import sys
import warnings

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

import hrljax
from hrljax import render
from hrljax.envs import make_config
from hrljax.hrl.config import TrainConfig

SMALL = ["--steps", "20", "--width", "160", "--height", "120"]
"""A short, small video."""


def _magenta(image: np.ndarray) -> np.ndarray:
  """(H, W) mask of the subgoal arrow's colour; nothing else in the corridor is purple."""
  r, g, b = (image[..., i].astype(int) for i in range(3))
  return (r > 100) & (b > 100) & (g < 0.5 * np.minimum(r, b))


def _read_video(path: str) -> np.ndarray:
  """(T, H, W, 3) uint8 frames of an MP4 or GIF."""
  if path.endswith(".mp4"):
    with warnings.catch_warnings():  # JAX's warning on the fork that starts ffmpeg
      warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
      with imageio.get_reader(path, format="FFMPEG") as reader:
        return np.stack([frame for frame in reader.iter_data()])
  return np.asarray(imageio.mimread(path))[..., :3]


def _check_outputs(png: str, video: str) -> tuple[np.ndarray, np.ndarray]:
  """The PNG and the video's frames, after checking they are files with content in them."""
  assert os.path.getsize(png) > 10_000 and os.path.getsize(video) > 5_000
  picture = imageio.imread(png)[..., :3]
  frames = _read_video(video)
  assert frames.shape == (20, 120, 160, 3)
  assert picture.std() > 20.0
  assert frames.reshape(20, -1).std(axis=1).min() > 20.0  # every frame, not blank
  return picture, frames


def test_random_rollout_writes_png_and_mp4(tmp_path, capsys):
  assert render.main(["--arena", "short", "--out", str(tmp_path), *SMALL]) == 0
  png, video = capsys.readouterr().out.split()
  assert (png, video) == (str(tmp_path / "layout.png"), str(tmp_path / "rollout.mp4"))
  picture, frames = _check_outputs(png, video)
  # No HL, no arrow (a few pixels of slack for the codec's chroma at edges).
  assert _magenta(picture).sum() <= 3
  assert _magenta(frames).reshape(20, -1).sum(axis=1).max() <= 3


@struct.dataclass
class FakeCarry:
  subgoal: jax.Array
  t: jax.Array


class FakePolicy:
  """`hrljax.load_policy`'s interface: rolls forward while its HL turns the subgoal 90 degrees
  counter-clockwise every 10 steps (0: +x, then 2: +y)."""

  config = TrainConfig(body="ball", agent="hrl", env=make_config("short"))

  def initial_carry(self) -> FakeCarry:
    return FakeCarry(subgoal=jnp.zeros((), jnp.int32), t=jnp.zeros((), jnp.int32))

  def act(self, obs, key, carry: FakeCarry):
    assert obs.minimap.shape == self.config.env.minimap_shape and key.shape == (2,)
    return jnp.array([1.0, 0.0]), FakeCarry(subgoal=(carry.t // 10 * 2) % 8, t=carry.t + 1)


@pytest.fixture
def fake_run(tmp_path, monkeypatch):
  run = tmp_path / "run"
  run.mkdir()
  loaded = []
  monkeypatch.setattr(hrljax, "load_policy", lambda d, member=0: loaded.append(d) or FakePolicy(),
                      raising=False)
  yield str(run)
  assert loaded == [str(run)]


def test_run_draws_the_subgoal_arrow(fake_run, capsys):
  assert render.main(["--run", fake_run, "--format", "gif", *SMALL]) == 0
  png, video = capsys.readouterr().out.split()
  assert (png, video) == (os.path.join(fake_run, "render", "layout.png"),
                          os.path.join(fake_run, "render", "rollout.gif"))
  picture, frames = _check_outputs(png, video)
  assert _magenta(picture).sum() > 50
  arrow = _magenta(frames)
  assert arrow.reshape(20, -1).sum(axis=1).min() > 10  # in every frame
  # The follow camera looks down +x: subgoal 2 (+y, steps 10-19) points left of subgoal 0.
  column = lambda mask: np.nonzero(mask)[1].mean()
  assert column(arrow[15]) < column(arrow[5]) - 5


def test_body_other_than_the_runs_is_one_line_exit_2(fake_run, capsys):
  assert render.main(["--run", fake_run, "--body", "ant"]) == 2
  assert capsys.readouterr().err == "error: body 'ant' is not the run's body 'ball'\n"


@pytest.mark.parametrize("argv, message", [
    (["--body", "octopus"], "error: unknown body 'octopus'; valid bodies: ball,"),
    (["--run", "/no/such/run"], "error: run folder '/no/such/run' does not exist"),
    (["--width", "161"], "error: width and height must be even"),
    (["--steps", "0"], "error: steps and fps must be at least 1"),
    (["--arena", "short", "--width", "2000"],
     "error: 2000x480 exceeds the model's offscreen buffer of 1280x720 pixels"),
])
def test_bad_input_is_one_line_exit_2(argv, message, capsys):
  assert render.main(argv) == 2
  err = capsys.readouterr().err
  assert err.startswith(message) and err.count("\n") == 1 and "Traceback" not in err


def test_module_entry_point_exits_2_without_traceback():
  proc = subprocess.run([sys.executable, "-m", "hrljax.render", "--body", "octopus"],
                        capture_output=True, text=True, timeout=120)
  assert proc.returncode == 2
  assert "Traceback" not in proc.stderr
  assert proc.stderr.splitlines()[-1].startswith("error: unknown body 'octopus'")


def test_mp4_falls_back_to_gif_without_ffmpeg(monkeypatch, capsys):
  def no_ffmpeg():
    raise RuntimeError("no ffmpeg exe could be found")
  monkeypatch.setattr(render.imageio_ffmpeg, "get_ffmpeg_exe", no_ffmpeg)
  assert render.video_format("mp4") == "gif" and render.video_format("gif") == "gif"
  assert capsys.readouterr().err == "warning: no ffmpeg found; writing a GIF instead\n"
