"""The training loop of `make train` and `make transfer`: a run directory around the pure,
jitted `Trainer.update`, with evaluation on held-out layouts, checkpoints, metrics and plots.

Run directory:
  config.json           the full `TrainConfig`
  source.json           (transfer only) where the initial parameters came from
  checkpoints/<update>/ orbax checkpoints (the newest `checkpoint.KEEP`)
  metrics.jsonl         one record per update ('train') and per evaluation ('eval')
  tensorboard/          the same scalars for TensorBoard
  learning_curve.png    return and success against env steps
  summary.json          the final evaluation, throughput and device
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import TrainConfig
from hrljax.hrl.train import Trainer, TrainState, make_train
from hrljax.run import checkpoint, configio, metrics, plots
from hrljax.run.errors import UserError

CONFIG_FILE = "config.json"
SOURCE_FILE = "source.json"
SUMMARY_FILE = "summary.json"
CHECKPOINT_DIR = "checkpoints"

RESUMABLE_CHANGES = ("total_steps", "eval_every")
"""Config fields a resumed run may change: to train longer, or to evaluate more or less often.
The traced functions read neither, and evaluation draws its own keys, so no training step
changes (`checkpoint_every` is not one of them: saving restarts the episodes)."""


def default_run_dir(cfg: TrainConfig, root: str = "runs", tag: str = "") -> str:
  """`runs/<agent>-<body>[-<tag>]-<YYYYmmdd-HHMMSS>`."""
  stamp = time.strftime("%Y%m%d-%H%M%S")
  parts = [cfg.agent, cfg.body] + ([tag] if tag else []) + [stamp]
  return os.path.join(root, "-".join(parts))


def load_config(run_dir: str) -> TrainConfig:
  """The config of an existing run.

  Raises:
    UserError: when `run_dir` is not a run directory or its config is unreadable.
  """
  path = os.path.join(run_dir, CONFIG_FILE)
  if not os.path.isfile(path):
    raise UserError(f"{run_dir} is not a run directory (no {CONFIG_FILE})")
  try:
    return configio.load(TrainConfig, path)
  except (ValueError, TypeError, json.JSONDecodeError) as e:
    raise UserError(f"cannot read {path}: {e}") from e


def prepare_run_dir(run_dir: str, cfg: TrainConfig, source: dict | None = None) -> bool:
  """Creates a new run directory or checks an existing one against `cfg`.

  Returns:
    Whether the run resumes (the directory already held this run).

  Raises:
    UserError: when the directory holds a run of another config (naming the differing
      fields), or holds something that is not a run.
  """
  if os.path.isdir(run_dir) and os.listdir(run_dir):
    old = load_config(run_dir)
    diff = configio.differences(old, cfg, ignore=RESUMABLE_CHANGES)
    if diff:
      raise UserError(f"{run_dir} holds a run with a different config ({', '.join(diff)}); "
                      f"give a new RUN= or the same settings to resume")
    _check_resumable(run_dir)
    configio.save(cfg, os.path.join(run_dir, CONFIG_FILE))
    return True
  os.makedirs(run_dir, exist_ok=True)
  configio.save(cfg, os.path.join(run_dir, CONFIG_FILE))
  if source is not None:
    with open(os.path.join(run_dir, SOURCE_FILE), "w") as f:
      json.dump(source, f, indent=2)
  return False


def _check_resumable(run_dir: str) -> None:
  """Refuses a run that has trained (metrics past update 0) but has no checkpoint left, e.g.
  one copied without its checkpoints, before anything in it is written."""
  if checkpoint.latest_update(os.path.join(run_dir, CHECKPOINT_DIR)) is not None:
    return
  done = max((r["update"] for r in metrics.read(run_dir)), default=0)
  if done > 0:
    raise UserError(f"{run_dir} has metrics up to update {done} but no checkpoint to resume "
                    f"from; give a new RUN= (or delete that folder to start it over)")


@dataclasses.dataclass(frozen=True)
class Compiled:
  """A config's trainer and its jitted functions."""

  trainer: Trainer
  init: Any
  restart: Any
  update: Any
  evaluate: Any


@functools.lru_cache(maxsize=4)
def _compiled(cfg: TrainConfig) -> Compiled:
  trainer = make_train(cfg)
  return Compiled(trainer=trainer, init=jax.jit(trainer.init), restart=jax.jit(trainer.restart),
                  update=jax.jit(trainer.update, donate_argnums=0),
                  evaluate=jax.jit(trainer.evaluate_params))


def compiled(cfg: TrainConfig) -> Compiled:
  """The trainer and jitted functions of `cfg`, shared by every run in this process whose
  config differs at most in `RESUMABLE_CHANGES` (which the traced functions never read)."""
  return _compiled(dataclasses.replace(cfg, **{f: getattr(TrainConfig, f)
                                               for f in RESUMABLE_CHANGES}))


def _checkpoint_of(state: TrainState) -> checkpoint.Checkpoint:
  return checkpoint.Checkpoint(hl=state.hl, ll=state.ll, rng=state.rng, update=state.update)


def _eval_scalars(ev) -> dict[str, float]:
  ev = jax.device_get(ev)
  return {"return": float(np.mean(ev.episode_return)),
          "success": float(np.mean(ev.success)),
          "length": float(np.mean(ev.length)),
          "return_std": float(np.std(ev.episode_return))}


class _Window:
  """Training-episode statistics accumulated between progress reports."""

  def __init__(self):
    self.episodes = self.returns = self.successes = 0.0

  def add(self, m) -> None:
    self.episodes += float(m.episodes)
    self.returns += float(m.return_sum)
    self.successes += float(m.success_sum)

  def scalars(self) -> dict[str, float]:
    n = self.episodes
    return {"episodes": n, "episode_return": self.returns / n if n else float("nan"),
            "success": self.successes / n if n else float("nan")}


def _finished_summary(run_dir: str, cfg: TrainConfig,
                      saved_update: int | None) -> dict[str, Any] | None:
  """The summary of a run whose newest checkpoint is already at `cfg.num_updates`, else None
  (so that asking again for a finished run leaves its summary, curve and metrics as they are)."""
  path = os.path.join(run_dir, SUMMARY_FILE)
  if saved_update is None or saved_update < cfg.num_updates or not os.path.isfile(path):
    return None
  with open(path) as f:
    summary = json.load(f)
  return summary if summary.get("complete") else None


def train(cfg: TrainConfig, run_dir: str, hl: LevelParams | None = None,
          ll: LevelParams | None = None, source: dict | None = None,
          time_budget_s: float | None = None, log=print) -> dict[str, Any]:
  """Trains (or resumes) the run in `run_dir` to `cfg.total_steps` env steps.

  Args:
    cfg: the run's config.
    run_dir: its directory; an existing run of the same config is resumed (one already
      complete is left untouched and its summary returned).
    hl: initial HL parameters and normaliser (transfer); ignored on resume.
    ll: initial LL parameters and normaliser (transfer); ignored on resume.
    source: what `hl`/`ll` came from, written to `source.json` (transfer).
    time_budget_s: stop (evaluated and checkpointed, resumable) after the first update that
      ends this many seconds after the call, setup and compiles included, e.g. to fit a
      command limit.
    log: where one-line messages go.

  Returns:
    The run's summary (also written to `summary.json`).
  """
  t_start = time.time()
  resumed = prepare_run_dir(run_dir, cfg, source)
  ckpt_dir = os.path.join(run_dir, CHECKPOINT_DIR)
  saved_update = checkpoint.latest_update(ckpt_dir) if resumed else None
  finished = _finished_summary(run_dir, cfg, saved_update)
  if finished is not None:
    log(f"{run_dir} is complete ({finished['env_steps']:,} env steps); nothing to train "
        f"(a larger --total-steps trains it further)")
    return finished
  fns = compiled(cfg)
  restart, update, evaluate = fns.restart, fns.update, fns.evaluate
  state = fns.init(jax.random.PRNGKey(cfg.seed), hl, ll)
  if saved_update is not None:
    saved = checkpoint.restore(ckpt_dir, _checkpoint_of(state), saved_update)
    state = restart(TrainState(hl=saved.hl, ll=saved.ll, carry=state.carry, rng=saved.rng,
                               update=saved.update))
    log(f"resuming {run_dir} at update {int(saved.update)}")
  start = int(state.update)
  eval_key = jax.random.PRNGKey(cfg.seed + 1_000_003)
  per_update = cfg.steps_per_update
  log(f"run {run_dir}: {cfg.agent} on {cfg.body}, {cfg.num_envs} envs, "
      f"{cfg.num_updates} updates of {per_update} env steps on {jax.devices()[0].device_kind}")
  record = metrics.MetricsLog(run_dir, start)
  bar = metrics.Progress(cfg.num_updates * per_update, start * per_update,
                         f"{cfg.agent}-{cfg.body}")
  window, last_eval = _Window(), {}
  train_time, first_call_end = 0.0, None

  def run_eval(u: int) -> dict[str, float]:
    hl_p = state.hl.params if state.hl is not None else None
    scalars = _eval_scalars(evaluate(hl_p, state.ll.params, jax.random.fold_in(eval_key, u)))
    record.write("eval", u, u * per_update, scalars)
    plots.learning_curve(run_dir, f"{cfg.agent} on {cfg.body} ({os.path.basename(run_dir)})")
    bar.write(f"update {u}  env steps {u * per_update:,}  held-out return "
              f"{scalars['return']:.1f}  success {100 * scalars['success']:.0f}%")
    return scalars

  def save(s: TrainState) -> None:
    checkpoint.save(ckpt_dir, _checkpoint_of(s))

  u = start
  try:
    if start == 0:
      last_eval = run_eval(0)
    while u < cfg.num_updates:
      t0 = time.time()
      state, m = update(state)
      m = jax.device_get(m)
      dt = time.time() - t0
      if first_call_end is None:
        first_call_end = dt
      else:
        train_time += dt
      u += 1
      window.add(m)
      scalars = {**metrics.flat_scalars(m), **window.scalars(), "seconds": dt,
                 "steps_per_sec": per_update / dt}
      record.write("train", u, u * per_update, scalars)
      bar.advance(per_update, ret=window.scalars()["episode_return"],
                  succ=window.scalars()["success"],
                  eval_succ=last_eval.get("success", float("nan")))
      out_of_time = time_budget_s is not None and time.time() - t_start > time_budget_s
      last = u == cfg.num_updates or out_of_time
      if u % cfg.eval_every == 0 or last:
        last_eval = run_eval(u)
        window = _Window()
      if u % cfg.checkpoint_every == 0 or last:
        save(state)
        state = restart(state)
      if out_of_time:
        log(f"time budget of {time_budget_s:.0f} s spent at update {u}; resume with "
            f"RUN={run_dir}")
        break
  except KeyboardInterrupt:
    bar.close()
    record.close()
    saved = checkpoint.latest_update(ckpt_dir)
    log(f"interrupted at update {u}; the last checkpoint is update {saved}: resume with "
        f"RUN={run_dir}")
    raise
  bar.close()
  record.close()
  timed = max(u - start - 1, 0)
  summary = {"run_dir": run_dir, "agent": cfg.agent, "body": cfg.body, "updates": u,
             "complete": u >= cfg.num_updates,
             "env_steps": u * per_update, "device": jax.devices()[0].device_kind,
             "wall_seconds": time.time() - t_start,
             "train_steps_per_sec": timed * per_update / train_time if train_time else None,
             "first_update_seconds": first_call_end, "final_eval": last_eval}
  with open(os.path.join(run_dir, SUMMARY_FILE), "w") as f:
    json.dump(summary, f, indent=2)
  log(f"done: {u * per_update:,} env steps; held-out return {last_eval.get('return', 0):.1f}, "
      f"success {100 * last_eval.get('success', 0):.0f}%; curve {run_dir}/{plots.CURVE_FILE}")
  return summary
