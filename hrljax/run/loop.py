"""The training loop of `make train` and `make transfer`: a run directory around the pure,
jitted `Population.update` (one or several seeds), with evaluation on held-out layouts,
checkpoints, metrics and plots (the run directory's layout: `hrljax.run.rundir`).

Faults it survives: a kill at any point (the next call resumes from the newest complete
checkpoint, dropping the metrics past it); SIGTERM or SIGINT (a checkpoint at the next update
boundary, then a normal return); a damaged newest checkpoint (the previous one, with a
warning); updates that turn non-finite (skipped, counted, and `MAX_SKIPPED_UPDATES` in a row
stop the run); a second process on the same directory (refused).

A run of several processes (`hrljax.run.devices`, `jax.distributed`) runs this loop in every
process alike: process 0 alone holds the lock and writes the run directory, every process
saves each checkpoint together (`checkpoint.save`) and reads them by itself, and all stop at
the same update (`devices.agreed`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import signal
import threading
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from hrljax.hrl.agent import LevelParams
from hrljax.hrl.config import TrainConfig
from hrljax.hrl.population import Population
from hrljax.hrl.trainer import Trainer, TrainState, make_train
from hrljax.run import (aot, cache, checkpoint, configio, devices, host, lock, metrics, plots,
                        rundir)
from hrljax.run.errors import RunFailed, UserError
from hrljax.run.source import Source

MAX_SKIPPED_UPDATES = 5
"""Updates in a row with a skipped level update (`Metrics.skipped_updates`) that stop a run."""


@dataclasses.dataclass(frozen=True)
class Compiled:
  """A config's trainer, its population and the population's jitted functions (placed on the
  devices of `placement`, None: one device)."""

  trainer: Trainer
  population: Population
  init: Any
  restart: Any
  update: Any
  evaluate: Any


@functools.lru_cache(maxsize=4)
def _compiled(cfg: TrainConfig, placement: devices.Placement | None = None) -> Compiled:
  trainer = make_train(cfg)
  pop = Population(trainer, cfg.population_size)
  if placement is not None:
    fns = devices.jit(pop, placement)
    return Compiled(trainer=trainer, population=pop, init=fns.init, restart=fns.restart,
                    update=fns.update, evaluate=fns.evaluate)
  store = cache.modules_dir()
  return Compiled(trainer=trainer, population=pop,
                  init=aot.Function(pop.init, "init", cfg, store),
                  restart=aot.Function(pop.restart, "restart", cfg, store),
                  update=aot.Function(pop.update, "update", cfg, store, donate=True),
                  evaluate=aot.Function(pop.evaluate_params, "evaluate", cfg, store))


def compiled(cfg: TrainConfig, placement: devices.Placement | None = None) -> Compiled:
  """The trainer and jitted population functions of `cfg` (on the devices of `placement`,
  `devices.placement`; None: one device, as always), shared by every run in this process
  whose config differs at most in `rundir.RESUMABLE_CHANGES` and in the members' seeds (which
  the traced functions never read: the keys are their arguments), not in how many there are."""
  key = dataclasses.replace(cfg, seed=0, seeds=tuple(range(cfg.population_size)),
                            **{f: getattr(TrainConfig, f) for f in rundir.RESUMABLE_CHANGES})
  return _compiled(key, placement)


def member_keys(seeds: tuple[int, ...], offset: int = 0) -> jax.Array:
  """(P, 2) the training keys `PRNGKey(seed + offset)` of a population's members."""
  return jnp.stack([jax.random.PRNGKey(s + offset) for s in seeds])


EVAL_KEY_OFFSET = 1_000_003
"""A member's evaluation keys: `PRNGKey(seed + EVAL_KEY_OFFSET)` folded with the update."""


def _checkpoint_of(state: TrainState) -> checkpoint.Checkpoint:
  return checkpoint.Checkpoint(hl=state.hl, ll=state.ll, rng=state.rng, update=state.update)


EAST_POINTING = (7, 0, 1)
"""The subgoals with a positive x component (south-east, east, north-east): the way to the goal
when no wall is in it."""


def eval_scalars(ev, i: int) -> dict[str, float]:
  """Member `i`'s evaluation as scalars: return, success and length as before populations, and
  what its HL asked for: the share of blocks per subgoal direction (`subgoal_0` east ...
  counter-clockwise), the entropy of that histogram (nats; log 8 = 2.08 is uniform), the share
  of blocks asking for a direction that is not east-pointing, the share asking for what the
  scripted HL would (`rule_agreement`: whether the HL steers to the gaps), the guiding reward
  per block, the x reached and the share of episodes that ended by a fall (`fall_share`:
  `hrljax.hrl.trainer.ended_by_fall`) (means over envs)."""
  counts = ev.subgoal_counts[i].sum(axis=0)
  share = counts / max(counts.sum(), 1)
  nonzero = share[share > 0]
  out = {"return": float(np.mean(ev.episode_return[i])),
         "success": float(np.mean(ev.success[i])),
         "length": float(np.mean(ev.length[i])),
         "return_std": float(np.std(ev.episode_return[i])),
         "x_reached": float(np.mean(ev.x_reached[i])),
         "guide_per_block": float(np.mean(ev.guide_per_block[i])),
         "fall_share": float(np.mean(ev.fell[i]))}
  if counts.sum():
    out.update({f"subgoal_{j}": float(v) for j, v in enumerate(share)})
    out["subgoal_entropy"] = float(-np.sum(nonzero * np.log(nonzero)))
    out["non_east_share"] = float(1 - share[list(EAST_POINTING)].sum())
    out["rule_agreement"] = float(ev.rule_blocks[i].sum() / counts.sum())
  return out


class _Window:
  """Training-episode statistics of each member accumulated between evaluations."""

  def __init__(self, size: int):
    self.episodes = np.zeros(size)
    self.returns = np.zeros(size)
    self.successes = np.zeros(size)

  def add(self, m) -> None:
    self.episodes += np.asarray(m.episodes)
    self.returns += np.asarray(m.return_sum)
    self.successes += np.asarray(m.success_sum)

  def scalars(self, i: int) -> dict[str, float]:
    n = self.episodes[i]
    return {"episodes": float(n),
            "episode_return": float(self.returns[i] / n) if n else float("nan"),
            "success": float(self.successes[i] / n) if n else float("nan")}

  def mean(self) -> tuple[float, float]:
    """(return, success) over every member's episodes in the window (nan when none ended)."""
    n = self.episodes.sum()
    if not n:
      return float("nan"), float("nan")
    return float(self.returns.sum() / n), float(self.successes.sum() / n)


def _finished_summary(run_dir: str, cfg: TrainConfig,
                      saved_update: int | None) -> dict[str, Any] | None:
  """The summary of a run whose newest checkpoint is already at `cfg.num_updates`, else None
  (so that asking again for a finished run leaves its summary, curve and metrics as they are)."""
  if saved_update is None or saved_update < cfg.num_updates:
    return None
  summary = rundir.read_summary(run_dir)
  return summary if summary is not None and summary.get("complete") else None


def _start_state(cfg: TrainConfig, fns: Compiled, ckpt_dir: str, resume: bool,
                 hl: LevelParams | None, ll: LevelParams | None, log) -> TrainState:
  """A fresh population state, or the one of the newest readable checkpoint (episodes
  restarted); each newer, unreadable one is moved aside (`checkpoint.set_aside`) with a
  one-line warning.

  Raises:
    UserError: when no checkpoint reads, naming the folder.
  """
  state = fns.init(member_keys(cfg.member_seeds), hl, ll)
  if not resume:
    return state
  try:
    saved, unreadable = checkpoint.restore_newest(ckpt_dir, _checkpoint_of(state))
  except checkpoint.Unreadable as e:
    raise UserError(f"{e}: the run cannot resume (a new RUN= starts over)") from e
  except ValueError as e:
    raise UserError(str(e)) from e
  devices.sync("hrljax: restored")  # before process 0 moves any checkpoint the others read
  for step, why in unreadable:
    where = checkpoint.set_aside(ckpt_dir, step) if devices.is_primary() else "aside"
    log(f"warning: checkpoint {why}; moved to {where}, resuming from update "
        f"{int(saved.update)}")
  log(f"resuming {os.path.dirname(ckpt_dir)} at update {int(saved.update)}")
  return fns.restart(TrainState(hl=saved.hl, ll=saved.ll, carry=state.carry, rng=saved.rng,
                                update=saved.update))


def _summary(run_dir: str, cfg: TrainConfig, updates: int, wall: float, timed: int,
             train_time: float, first_call: float | None,
             last_eval: list[dict[str, float]],
             compiled_with: dict[str, Any] | None,
             spent: dict[str, float] | None = None) -> dict[str, Any]:
  """The run's summary: per member and over the population (see `population_summary`), and
  where this call's wall time went (`spent`: seconds by activity, `_Report.spent`)."""
  per_update = cfg.steps_per_update
  members = metrics.member_summaries(metrics.read(run_dir), cfg.member_seeds)
  for m, ev in zip(members, last_eval):
    m["final_eval"] = ev
  rate = timed * per_update / train_time if train_time else None
  return {"run_dir": run_dir, "agent": cfg.agent, "body": cfg.body,
          "seeds": list(cfg.member_seeds), "updates": updates,
          "complete": updates >= cfg.num_updates, "env_steps": updates * per_update,
          "population_env_steps": updates * per_update * cfg.population_size,
          "device": jax.devices()[0].device_kind, "host": host.describe(), "wall_seconds": wall,
          "train_steps_per_sec": rate,
          "population_steps_per_sec": rate * cfg.population_size if rate else None,
          "first_update_seconds": first_call, "compile": compiled_with,
          "seconds": spent or {},
          "final_eval": metrics.mean_of(last_eval), "members": members,
          "aggregate": metrics.aggregate(members)}


class _StopOnSignals:
  """SIGTERM and SIGINT (preemption, Ctrl-C) while training: the first is noted, for the loop
  to checkpoint and return at the next update boundary; a second interrupts at once
  (KeyboardInterrupt). Handlers are installed only in the main thread (where Python runs them)
  and the previous ones restored on exit.

  Attributes:
    by: the name of the signal that asked to stop ('SIGTERM', 'SIGINT'), or None.
  """

  SIGNALS = (signal.SIGTERM, signal.SIGINT)

  def __init__(self):
    self.by = None
    self._before = {}

  def __enter__(self) -> "_StopOnSignals":
    if threading.current_thread() is threading.main_thread():
      self._before = {s: signal.signal(s, self._note) for s in self.SIGNALS}
    return self

  def __exit__(self, *exc) -> None:
    for s, handler in self._before.items():
      signal.signal(s, handler)

  def _note(self, signum: int, frame) -> None:
    if self.by is not None:
      raise KeyboardInterrupt
    self.by = signal.Signals(signum).name


def _check_skips(run_dir: str, ckpt_dir: str, u: int, skips: int) -> None:
  """Raises RunFailed when `skips` updates in a row, the last `u`, were skipped."""
  if skips < MAX_SKIPPED_UPDATES:
    return
  raise RunFailed(f"updates {u - skips + 1}-{u} of {run_dir} all turned non-finite (NaN or "
                  f"infinite loss, gradient or parameters) and were skipped; stopped with the "
                  f"last checkpoint, update {checkpoint.latest_update(ckpt_dir)}, intact")


def _write_summary(run_dir: str, summary: dict[str, Any]) -> None:
  if devices.is_primary():
    configio.write_atomic(os.path.join(run_dir, rundir.SUMMARY_FILE),
                          json.dumps(summary, indent=2))


def train(cfg: TrainConfig, run_dir: str, hl: LevelParams | None = None,
          ll: LevelParams | None = None, source: Source | None = None,
          time_budget_s: float | None = None, log=print,
          placement: devices.Placement | None = None) -> dict[str, Any]:
  """Trains (or resumes) the population run in `run_dir` to `cfg.total_steps` env steps per
  member, holding the directory's lock (`hrljax.run.lock`) throughout.

  Args:
    cfg: the run's config (`cfg.member_seeds` are its members).
    run_dir: its directory; an existing run of the same config is resumed (one already
      complete is left untouched and its summary returned).
    hl: initial HL parameters and normaliser of every member, (P, ...) (transfer); ignored on
      resume.
    ll: initial LL parameters and normaliser, (P, ...) (transfer); ignored on resume.
    source: what `hl`/`ll` came from, written to `source.json` (transfer).
    time_budget_s: stop (evaluated and checkpointed, resumable) after the first update that
      ends this many seconds after the call, setup and compiles included, e.g. to fit a
      command limit.
    log: where one-line messages go.
    placement: the devices to train on (`devices.placement`); None: one device. In a
      multi-process run (`devices.initialize`) every process calls `train` alike, with the
      same arguments; process 0 alone writes the run directory and holds its lock.

  Returns:
    The run's summary (also written to `summary.json`); after SIGTERM or SIGINT, that of the
    checkpoint written at the next update boundary.

  Raises:
    ValueError: on an invalid `cfg` (validated here, where every run enters: the command line,
      a transfer, a study and a library call alike), before anything is written.
    UserError: on a directory that cannot take the run (`rundir.check_run_dir`), one another
      process trains in, or a negative time budget, before anything is written.
    RunFailed: after `MAX_SKIPPED_UPDATES` non-finite updates in a row.
  """
  t_start = time.time()
  cfg.validate()
  if time_budget_s is not None and not time_budget_s >= 0:
    raise UserError(f"--time-budget-s must be >= 0, got {time_budget_s}")
  rundir.check_run_dir(run_dir, cfg)
  rundir.make_dir(run_dir)
  held = lock.hold(run_dir) if devices.is_primary() else contextlib.nullcontext()
  with held, _StopOnSignals() as stop:
    return _train(cfg, run_dir, hl, ll, source, time_budget_s, log, stop, t_start, placement)


class _Report:
  """What a run records and shows while it trains: every update's metrics per member (JSONL and
  TensorBoard) and the progress bar; every evaluation's records, learning curve and line; the
  timings of the summary.

  Attributes:
    window: training-episode statistics since the last evaluation.
    last_eval: each member's latest evaluation scalars ({} before the first).
  """

  def __init__(self, run_dir: str, cfg: TrainConfig, fns: Compiled, start: int,
               compiled_with: dict[str, Any]):
    self.run_dir, self.cfg, self.fns, self.start = run_dir, cfg, fns, start
    self.compiled_with = compiled_with
    size, per_update = cfg.population_size, cfg.steps_per_update
    self.record = (metrics.MetricsLog(run_dir, start, size) if devices.is_primary()
                   else metrics.NoLog())
    self.bar = metrics.Progress(cfg.num_updates * per_update, start * per_update,
                                f"{cfg.agent}-{cfg.body}" + (f" x{size}" if size > 1 else ""))
    self.window, self.last_eval = _Window(size), [{} for _ in range(size)]
    self.shown = {"ret": float("nan"), "succ": float("nan")}
    self.train_time, self.first_call = 0.0, None
    self.eval_time, self.evaluations, self.checkpoint_time = 0.0, 0, 0.0

  def evaluate(self, state: TrainState, u: int) -> None:
    """Evaluates every member at update `u`: records, the curve, one line; a new window."""
    t0 = time.time()
    cfg, size, per_update = self.cfg, self.cfg.population_size, self.cfg.steps_per_update
    ev = jax.device_get(self.fns.evaluate(*_eval_args(cfg, state, u)))
    scalars = [eval_scalars(ev, i) for i in range(size)]
    for i, sc in enumerate(scalars):
      self.record.write("eval", u, u * per_update, sc, member=i)
    if devices.is_primary():
      plots.learning_curve(self.run_dir,
                           f"{cfg.agent} on {cfg.body} ({os.path.basename(self.run_dir)})")
    succ = [sc["success"] for sc in scalars]
    spread = "" if size == 1 else f" (members {100 * min(succ):.0f}-{100 * max(succ):.0f}%)"
    self.bar.write(f"update {u}  env steps {u * per_update:,}  held-out return "
                   f"{np.mean([sc['return'] for sc in scalars]):.1f}  success "
                   f"{100 * np.mean(succ):.0f}%{spread}")
    self.last_eval, self.window = scalars, _Window(size)
    devices.sync("hrljax: evaluated")  # the others wait here, not in a collective, for the plot
    self.eval_time += time.time() - t0
    self.evaluations += 1

  def checkpoint(self, ckpt_dir: str, state: TrainState) -> TrainState:
    """Saves `state` as update `state.update`'s checkpoint; the state with fresh episodes."""
    t0 = time.time()
    checkpoint.save(ckpt_dir, _checkpoint_of(state))
    state = self.fns.restart(state)
    jax.block_until_ready(state)
    self.checkpoint_time += time.time() - t0
    return state

  def spent(self, wall: float) -> dict[str, float]:
    """This call's wall seconds by activity: compiling (or loading) the functions, updates
    (the first one apart), evaluations (held-out episodes, their records and the curve),
    checkpoints (with the episodes' restart), and the rest (resuming, logging, closing)."""
    parts = {"compile": (self.compiled_with or {}).get("seconds", 0.0),
             "updates": self.train_time, "first_update": self.first_call or 0.0,
             "evaluations": self.eval_time, "checkpoints": self.checkpoint_time}
    return {**parts, "evaluations_count": self.evaluations,
            "other": wall - sum(parts.values())}

  def update(self, u: int, m, dt: float) -> None:
    """Records update `u`'s (P,) metrics `m`, which took `dt` seconds, and advances the bar."""
    size, per_update = self.cfg.population_size, self.cfg.steps_per_update
    if self.first_call is None:
      self.first_call = dt
    else:
      self.train_time += dt
    self.window.add(m)
    speed = {"seconds": dt, "steps_per_sec": per_update / dt,
             "population_steps_per_sec": size * per_update / dt}
    for i in range(size):
      scalars = {**metrics.flat_scalars(jax.tree.map(lambda x: x[i], m)),
                 **self.window.scalars(i), **speed}
      self.record.write("train", u, u * per_update, scalars, member=i)
    ret, succ = self.window.mean()
    if np.isfinite(ret):
      self.shown = {"ret": ret, "succ": succ}
    self.bar.advance(per_update, **self.shown, eval_succ=float(
        np.mean([e.get("success", np.nan) for e in self.last_eval])))

  def summary(self, u: int, wall: float) -> dict[str, Any]:
    """The run's summary at update `u` after `wall` seconds (the first call's compile is timed
    apart from the updates after it)."""
    return _summary(self.run_dir, self.cfg, u, wall, max(u - self.start - 1, 0),
                    self.train_time, self.first_call, self.last_eval, self.compiled_with,
                    self.spent(wall))

  def close(self) -> None:
    self.bar.close()
    self.record.close()


def _resume(cfg: TrainConfig, run_dir: str, hl: LevelParams | None, ll: LevelParams | None,
            source: Source | None, log, placement: devices.Placement | None
            ) -> tuple[Compiled, TrainState] | dict[str, Any]:
  """Prepares `run_dir` (process 0 writes it, the others check it after) and the state to
  train from: a fresh one, or the newest checkpoint's; or, for a run already complete, its
  summary."""
  resumed = devices.primary_first(lambda: rundir.prepare_run_dir(run_dir, cfg, source),
                                  lambda: rundir.check_run_dir(run_dir, cfg))
  ckpt_dir = os.path.join(run_dir, rundir.CHECKPOINT_DIR)
  saved_update = checkpoint.latest_update(ckpt_dir) if resumed else None
  finished = _finished_summary(run_dir, cfg, saved_update)
  if finished is not None:
    log(f"{run_dir} is complete ({finished['env_steps']:,} env steps); nothing to train "
        f"(a larger --total-steps trains it further)")
    return finished
  fns = compiled(cfg, placement)
  state = _start_state(cfg, fns, ckpt_dir, saved_update is not None, hl, ll, log)
  size = cfg.population_size
  members = "" if size == 1 else f"{size} members (seeds {' '.join(map(str, cfg.member_seeds))}), "
  log(f"run {run_dir}: {cfg.agent} on {cfg.body}, {members}{cfg.num_envs} envs, "
      f"{cfg.num_updates} updates of {cfg.steps_per_update} env steps on "
      f"{jax.devices()[0].device_kind}"
      + ("" if placement is None else f" x{placement.count} ({placement.shard} split)"))
  return fns, state


def _eval_args(cfg: TrainConfig, state: TrainState, u: int) -> tuple:
  """The arguments of `Population.evaluate_params` at update `u`: HL and LL parameters and the
  members' evaluation keys, `PRNGKey(seed + EVAL_KEY_OFFSET)` folded with `u`."""
  hl = state.hl.params if state.hl is not None else None
  return hl, state.ll.params, eval_keys(cfg.member_seeds, u)


def eval_keys(seeds: tuple[int, ...], u: int) -> jax.Array:
  """(P, 2) the members' evaluation keys at update `u`: `PRNGKey(seed + EVAL_KEY_OFFSET)`
  folded with `u` (`hrljax.evaluate` replays them)."""
  return jax.vmap(jax.random.fold_in, in_axes=(0, None))(
      member_keys(seeds, EVAL_KEY_OFFSET), u)


def _prepare(fns: Compiled, state: TrainState, eval_args: tuple, log) -> dict[str, Any]:
  """The update, restart and evaluation executables made ready side by side, their modules
  loaded from the store or traced (`aot.prepare`), with one line saying which and how long.

  Returns:
    {'seconds': the wall time, 'functions': {name: 'loaded' | 'traced'}} for the summary.
  """
  t0 = time.time()
  events = aot.prepare([(fns.update, (state,)), (fns.restart, (state,)),
                        (fns.evaluate, eval_args)])
  seconds = time.time() - t0
  if events:
    log(f"compiled in {seconds:.1f} s: "
        + ", ".join(f"{name} {how} ({s:.1f} s)" for name, how, s in events))
  return {"seconds": seconds, "functions": {name: how for name, how, _ in events}}


def _step(fns: Compiled, state: TrainState) -> tuple[TrainState, Any, float]:
  """One jitted update of every member: the new state, its metrics on the host, seconds."""
  t0 = time.time()
  state, m = fns.update(state)
  m = jax.device_get(m)
  return state, m, time.time() - t0


def _train(cfg: TrainConfig, run_dir: str, hl: LevelParams | None, ll: LevelParams | None,
           source: Source | None, time_budget_s: float | None, log, stop: _StopOnSignals,
           t_start: float, placement: devices.Placement | None) -> dict[str, Any]:
  """`train` inside the run directory's lock: resume, then step, report, evaluate and
  checkpoint until the run is complete, its time budget is spent or a signal asks to stop
  (in every process at the same update, `devices.agreed`)."""
  resumed = _resume(cfg, run_dir, hl, ll, source, log, placement)
  if isinstance(resumed, dict):
    return resumed
  fns, state = resumed
  ckpt_dir = os.path.join(run_dir, rundir.CHECKPOINT_DIR)
  u = int(state.update)
  compiled_with = _prepare(fns, state, _eval_args(cfg, state, u), log)
  report, skips = _Report(run_dir, cfg, fns, u, compiled_with), 0
  try:
    if u == 0:
      report.evaluate(state, 0)
    while u < cfg.num_updates:
      state, m, dt = _step(fns, state)
      u += 1
      skips = skips + 1 if np.any(np.asarray(m.skipped_updates) > 0) else 0
      report.update(u, m, dt)
      _check_skips(run_dir, ckpt_dir, u, skips)
      out_of_time = time_budget_s is not None and time.time() - t_start > time_budget_s
      out_of_time, stop.by = devices.agreed(out_of_time, stop.by)
      last = u == cfg.num_updates or out_of_time or stop.by is not None
      if u % cfg.eval_every == 0 or (last and stop.by is None):
        report.evaluate(state, u)
      if (u % cfg.checkpoint_every == 0 or last) and not skips:
        state = report.checkpoint(ckpt_dir, state)
      if stop.by is not None:
        log(f"{stop.by}: stopped at update {u}, the last checkpoint is update "
            f"{checkpoint.latest_update(ckpt_dir)}; resume with RUN={run_dir}")
        break
      if out_of_time:
        log(f"time budget of {time_budget_s:.0f} s spent at update {u}; resume with "
            f"RUN={run_dir}")
        break
  except KeyboardInterrupt:
    saved = checkpoint.latest_update(ckpt_dir)
    log(f"interrupted at update {u}; the last checkpoint is update {saved}: resume with "
        f"RUN={run_dir}")
    raise
  finally:
    report.close()
  devices.sync("hrljax: metrics closed")  # the others' summaries read process 0's metrics
  summary = report.summary(u, time.time() - t_start)
  _write_summary(run_dir, summary)
  if stop.by is None:
    log(_done_line(run_dir, cfg, summary))
  return summary


def _done_line(run_dir: str, cfg: TrainConfig, summary: dict[str, Any]) -> str:
  """The line a finished run ends with: its env steps, final evaluation and curve."""
  fe, many = summary["final_eval"], cfg.population_size > 1
  return (f"done: {summary['env_steps']:,} env steps{' per member' if many else ''}; held-out "
          f"return {fe.get('return', 0):.1f}, success {100 * fe.get('success', 0):.0f}%"
          + (" (mean over members)" if many else "") + f"; curve {run_dir}/{plots.CURVE_FILE}")
