"""A run directory: its file names, reading one back, creating or checking one for a run,
finding the newest run of a body (a transfer's source) and unpacking one from an archive.

Layout (written by `hrljax.run.loop.train`):
  .lock                 held (flock) by the one process training there
  config.json           the full `TrainConfig`
  source.json           (transfer only) where the initial parameters came from
  checkpoints/<update>/ orbax checkpoints (the newest `checkpoint.KEEP`)
  metrics.jsonl         one record per member and update ('train') and per member and
                        evaluation ('eval'), each with its `member` index
  tensorboard/          the same scalars for TensorBoard, one folder per member
  learning_curve.png    return and success against env steps (members and their mean)
  summary.json          the final evaluation per member and over the population, throughput
  TRANSFER_ONLY         (a copy made by `transfer_only_copy`) the optimiser states are zeros:
                        a source to transfer from, never to resume
"""

from __future__ import annotations

import functools
import glob
import json
import os
import re
import shutil
import sys
import tarfile
import tempfile
import time

import jax
import numpy as np

from hrljax.envs.corridor import CorridorEnv
from hrljax.envs.walkers import get_walker
from hrljax.hrl.acting import make_actor
from hrljax.hrl.config import TrainConfig
from hrljax.hrl.trainer import fresh_levels
from hrljax.run import checkpoint, configio, lock, metrics
from hrljax.run.errors import UserError, check_writable_dir
from hrljax.run.source import SOURCE_FILE, Source

CONFIG_FILE = "config.json"
SUMMARY_FILE = "summary.json"
CHECKPOINT_DIR = "checkpoints"

RESUMABLE_CHANGES = ("total_steps", "eval_every")
"""Config fields a resumed run may change: to train longer, or to evaluate more or less often.
The traced functions read neither, and evaluation draws its own keys, so no training step
changes (`checkpoint_every` is not one of them: saving restarts the episodes)."""
TRANSFER_ONLY_FILE = "TRANSFER_ONLY"
"""Marks a run directory whose checkpoint keeps the parameters and normalisers but not the
optimiser states (`transfer_only_copy`): transfers read it, training refuses to resume it."""


def default_run_dir(cfg: TrainConfig, root: str = "runs", tag: str = "") -> str:
  """`runs/<agent>-<body>[-<tag>]-<YYYYmmdd-HHMMSS>`."""
  stamp = time.strftime("%Y%m%d-%H%M%S")
  parts = [cfg.agent, cfg.body] + ([tag] if tag else []) + [stamp]
  return os.path.join(root, "-".join(parts))


def load_config(run_dir: str) -> TrainConfig:
  """The config of an existing run, checked as the command line checks it (every field's
  type, choice and range).

  Raises:
    UserError: when `run_dir` is not a run directory or its config is unreadable or invalid,
      naming the file and the field.
  """
  path = os.path.join(run_dir, CONFIG_FILE)
  if not os.path.isfile(path):
    raise UserError(f"{run_dir} is not a run directory (no {CONFIG_FILE})")
  try:
    return configio.load_valid(TrainConfig, path)
  except ValueError as e:
    raise UserError(str(e)) from e


def read_summary(run_dir: str) -> dict | None:
  """The run's `SUMMARY_FILE` (written when a call of it ends), or None before there is one."""
  path = os.path.join(run_dir, SUMMARY_FILE)
  if not os.path.isfile(path):
    return None
  with open(path) as f:
    return json.load(f)


def _entries(run_dir: str) -> list[str]:
  """What `run_dir` holds besides its lock and files left half-written (`*.tmp`)."""
  if not os.path.isdir(run_dir):
    return []
  return [n for n in os.listdir(run_dir) if n != lock.LOCK_FILE and not n.endswith(".tmp")]


def check_run_dir(run_dir: str, cfg: TrainConfig) -> bool:
  """Refuses, before anything is written, a `run_dir` that cannot take this run.

  Returns:
    Whether it holds this run already (which then resumes).

  Raises:
    UserError: when `run_dir` is a file or cannot be written, holds something that is not a
      run, holds a run of another config (naming the differing fields), or a run that cannot
      resume.
  """
  check_writable_dir(run_dir, "the run directory")
  if not _entries(run_dir):
    return False
  old = load_config(run_dir)
  diff = configio.differences(old, cfg, ignore=RESUMABLE_CHANGES)
  if diff:
    raise UserError(f"{run_dir} holds a run with a different config ({', '.join(diff)}); "
                    f"give a new RUN= or the same settings to resume")
  _check_resumable(run_dir)
  return True


def make_dir(run_dir: str) -> None:
  """Creates `run_dir` (and its parents) unless it exists; UserError when it cannot."""
  try:
    os.makedirs(run_dir, exist_ok=True)
  except OSError as e:
    raise UserError(f"cannot create the run directory {run_dir}: {e.strerror or e}") from e


def prepare_run_dir(run_dir: str, cfg: TrainConfig, source: Source | None = None) -> bool:
  """Creates a new run directory or checks an existing one against `cfg` (`check_run_dir`),
  then writes the config (and, for a new run, the source).

  Returns:
    Whether the run resumes (the directory already held this run).

  Raises:
    UserError: as `check_run_dir`, or when the directory cannot be created.
  """
  resumed = check_run_dir(run_dir, cfg)
  make_dir(run_dir)
  configio.save(cfg, os.path.join(run_dir, CONFIG_FILE))
  if source is not None and not resumed:
    configio.save(source, os.path.join(run_dir, SOURCE_FILE))
  return resumed


def _check_resumable(run_dir: str) -> None:
  """Refuses a run that has trained (metrics past update 0) but has no checkpoint left, e.g.
  one copied without its checkpoints, and a transfer-only copy, before anything in it is
  written."""
  if os.path.exists(os.path.join(run_dir, TRANSFER_ONLY_FILE)):
    raise UserError(f"{run_dir} is a transfer-only copy (its checkpoint has no optimiser "
                    f"states): transfer from it, or train on in the run it was copied from")
  if checkpoint.latest_update(os.path.join(run_dir, CHECKPOINT_DIR)) is not None:
    return
  done = max((r["update"] for r in metrics.read(run_dir)), default=0)
  if done > 0:
    raise UserError(f"{run_dir} has metrics up to update {done} but no checkpoint to resume "
                    f"from; give a new RUN= (or delete that folder to start it over)")


def transfer_only_copy(run_dir: str, out_dir: str) -> int:
  """Copies `run_dir` to the new `out_dir` for transfers alone: its newest readable checkpoint
  with every optimiser state zeroed (Adam's two moments are two thirds of a checkpoint and
  zeros compress to nothing: three ball members pack into 7.6 MB instead of 22.2 MB), the
  run's other top-level files but its lock (config, metrics, summary, curve, source) and the
  `TRANSFER_ONLY_FILE` marker, which makes training refuse to resume the copy.

  Returns:
    The update of the checkpoint copied.

  Raises:
    UserError: when `run_dir` holds no readable checkpoint or `out_dir` exists.
  """
  if os.path.exists(out_dir):
    raise UserError(f"{out_dir} exists; a transfer-only copy goes into a new folder")
  _, saved, _ = load_population(run_dir)
  zero = lambda tree: jax.tree.map(np.zeros_like, jax.device_get(tree))
  strip = lambda level: None if level is None else level.replace(opt_state=zero(level.opt_state))
  make_dir(out_dir)
  checkpoint.save(os.path.join(out_dir, CHECKPOINT_DIR),
                  saved.replace(hl=strip(saved.hl), ll=strip(saved.ll)))
  for entry in os.scandir(run_dir):
    if entry.is_file() and entry.name != lock.LOCK_FILE:
      shutil.copy2(entry.path, os.path.join(out_dir, entry.name))
  with open(os.path.join(out_dir, TRANSFER_ONLY_FILE), "w") as f:
    json.dump({"copied_from": run_dir, "update": int(saved.update)}, f)
  return int(saved.update)


def newest_run(body: str, agent: str, root: str = "runs") -> str:
  """The newest run directory under `root` of `agent` on `body` holding a checkpoint (the
  default source of a transfer).

  Raises:
    UserError: when there is none, saying which `make train` command makes one.
  """
  runs = []
  for config_path in glob.glob(os.path.join(root, "*", CONFIG_FILE)):
    run_dir = os.path.dirname(config_path)
    try:
      cfg = load_config(run_dir)
    except UserError:
      continue
    ckpts = os.path.join(run_dir, CHECKPOINT_DIR)
    if cfg.body == body and cfg.agent == agent and os.path.isdir(ckpts) and os.listdir(ckpts):
      runs.append((os.path.getmtime(ckpts), run_dir))
  if not runs:
    extra = "" if agent == "hrl" else f" AGENT={agent}"
    raise UserError(f"no {agent} run of {body} under {root}/; make one with "
                    f"`make train BODY={body}{extra}` or give CKPT=<run dir>")
  return max(runs)[1]


ARCHIVE_SUFFIXES = (".tgz", ".tar.gz")
"""What a run archive's name ends with (a gzipped tar of one run directory)."""
UNPACKED_DIR = "unpacked"
"""Where, under the runs root, `unpack_run` extracts archives: one folder per archive name."""


def unpack_run(archive: str, root: str = "runs") -> str:
  """The run directory inside `archive` (a gzipped tar of one run directory, such as a results
  page's transfer-only source), extracted into `root/unpacked/<archive name>/` the first time,
  atomically, and read from there after.

  Raises:
    UserError: when the archive cannot be read, holds no run or several (a run: a folder with
      `config.json`), or its folder under `root/unpacked/` holds another run.
  """
  stem = re.sub(r"(\.tgz|\.tar\.gz)$", "", os.path.basename(archive))
  out = os.path.join(root, UNPACKED_DIR, stem)
  try:
    with tarfile.open(archive, "r:gz") as tar:
      configs = [m for m in tar.getmembers()
                 if m.isfile() and os.path.basename(m.name) == CONFIG_FILE]
      if len(configs) != 1:
        raise UserError(f"{archive} holds {len(configs)} runs (folders with {CONFIG_FILE}); "
                        f"CKPT= takes an archive of one run")
      inner = os.path.dirname(configs[0].name)
      config = tar.extractfile(configs[0]).read()
      run_dir = os.path.join(out, inner)
      if os.path.exists(out):
        try:
          with open(os.path.join(run_dir, CONFIG_FILE), "rb") as f:
            if f.read() == config:
              return run_dir
        except OSError:
          pass
        raise UserError(f"{out} holds another run than {archive}; move it away to unpack this "
                        f"archive, or give CKPT=<run dir>")
      os.makedirs(os.path.dirname(out), exist_ok=True)
      tmp = tempfile.mkdtemp(dir=os.path.dirname(out), prefix=f".{stem}-")
      try:
        tar.extractall(tmp, filter="data")
        os.replace(tmp, out)
      except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
  except (OSError, tarfile.TarError, EOFError) as e:
    raise UserError(f"cannot read the run archive {archive}: {e}") from e
  print(f"unpacked {archive} into {run_dir}")
  return run_dir


def load_population(run_dir: str) -> tuple[TrainConfig, checkpoint.Checkpoint, int]:
  """The config, newest readable checkpoint (every member, (P, ...) leaves; a warning line on
  stderr for each newer one that is unreadable) and the body's action size of a run directory.

  No trainer is built: the checkpoint's structure comes from the actor and the held-out env
  (for the observations' shapes), without rollouts or the training env.

  Raises:
    UserError: when `run_dir` is not a run directory or holds no readable checkpoint.
  """
  cfg = load_config(run_dir)
  walker = get_walker(cfg.body)
  env = CorridorEnv(cfg.env, walker, "eval")
  init_levels = functools.partial(fresh_levels, cfg, make_actor(cfg, walker.action_size), env)
  ckpt_dir = os.path.join(run_dir, CHECKPOINT_DIR)
  try:
    saved, unreadable = checkpoint.restore_newest(
        ckpt_dir, checkpoint.like(init_levels, cfg.population_size))
  except FileNotFoundError as e:
    raise UserError(f"{run_dir} holds no checkpoint yet") from e
  except (checkpoint.Unreadable, ValueError) as e:
    raise UserError(f"cannot read the checkpoint of {run_dir}: {e}") from e
  for _, why in unreadable:
    print(f"warning: checkpoint {why}; using update {int(saved.update)}", file=sys.stderr)
  return cfg, saved, walker.action_size
