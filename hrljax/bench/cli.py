"""`python -m hrljax.bench`: measures the parts in one process and writes results/.

Runs, for each number of envs and each selected part, compile, two warm-up calls and the timed
calls (see `hrljax.bench.timing`), writing the JSON and markdown after every part so that a run
cut short keeps what it measured; prints the table with the ratios at the end. With
`--populations` (or `--population-search`), (c) is measured as populations of several members
(`hrljax.hrl.population`), a row per population size.
"""

from __future__ import annotations

import dataclasses
import datetime
import os
import sys
import time
import traceback
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from hrljax.bench import report, scaling
from hrljax.bench.brax_peer import BraxCorridor, brax_kwargs, n_params, run_brax_ppo
from hrljax.bench.config import PART_LABELS, TARGET_MIN_ENVS, BenchConfig
from hrljax.bench.floor import FloorEnv
from hrljax.bench.report import Meta, PopulationRow, PopulationSearch, Result
from hrljax.bench.rollouts import (Physics, env_step_rollout, first_carry, floor_rollout,
                                   walls_physics_rollout)
from hrljax.bench.timing import measure
from hrljax.envs import CorridorEnv, make_config, make_env
from hrljax.hrl.acting import make_actor
from hrljax.hrl.config import TrainConfig
from hrljax.hrl.population import Population
from hrljax.hrl.trainer import make_train
from hrljax.run import devices, host
from hrljax.run.errors import UserError, check_writable_dir, parse_flags
from hrljax.run.loop import member_keys


def train_config(cfg: BenchConfig, num_envs: int, members: int | None = None) -> TrainConfig:
  """The training config of (c) and (d) at `num_envs` (per member of a population of `members`,
  seeds `cfg.seed`, `cfg.seed` + 1, ...); its env is the one every part steps."""
  seeds = () if members is None else tuple(range(cfg.seed, cfg.seed + members))
  return TrainConfig(body=cfg.body, num_envs=num_envs, seed=cfg.seed, seeds=seeds,
                     env=make_config(cfg.arena, physics=cfg.physics))


def validate(cfg: BenchConfig) -> None:
  """Raises ValueError with a one-line message on bad input (`cfg` resolved)."""
  cfg.validate()
  for path, what in ((os.path.dirname(cfg.out or "") or ".", "the --out folder"),
                     (cfg.profile, "the --profile folder")):
    if path is not None:
      try:
        check_writable_dir(path, what)
      except UserError as e:
        raise ValueError(str(e)) from e
  if cfg.devices:
    try:
      devices.check_count(cfg.devices)
    except UserError as e:
      raise ValueError(str(e)) from e
  for n in cfg.num_envs:
    tcfg = train_config(cfg, n)
    tcfg.validate()
    if "d" in cfg.parts and n % tcfg.ll.num_minibatches:
      raise ValueError(f"(d) splits the envs into ll.num_minibatches={tcfg.ll.num_minibatches} "
                       f"minibatches of whole trajectories: num_envs {n} is not a multiple")


class Bench:
  """Runs the parts for one resolved, validated config; `run(part, num_envs) -> Result`."""

  def __init__(self, cfg: BenchConfig):
    self.cfg = cfg
    self.env_cfg = make_config(cfg.arena, physics=cfg.physics)
    self.env = make_env(cfg.body, config=self.env_cfg, batch_size=max(cfg.num_envs))
    self.substeps = self.env_cfg.n_substeps
    self._reset = jax.jit(jax.vmap(self.env.reset))

  def run(self, part: str, num_envs: int) -> Result:
    """Measures `part` at `num_envs`."""
    return getattr(self, f"_part_{part}")(num_envs)

  def _keys(self, num_envs: int) -> jax.Array:
    return jax.random.split(jax.random.PRNGKey(self.cfg.seed), num_envs)

  def _profile_dir(self, part: str, num_envs: int) -> str | None:
    return None if self.cfg.profile is None else os.path.join(self.cfg.profile,
                                                              f"{part}-{num_envs}")

  def _rollout(self, part: str, num_envs: int, fn, state) -> Result:
    timing, _ = measure(fn, first_carry(state, self.cfg.seed), self.cfg.reps,
                        profile_dir=self._profile_dir(part, num_envs) if part == "b" else None,
                        label=part, lock_path=self.cfg.timing_lock)
    return Result(part, num_envs, num_envs * self.cfg.steps, self.substeps, timing)

  def _part_floor(self, num_envs: int) -> Result:
    floor = FloorEnv(self.env_cfg, self.env.walker, batch_size=num_envs)
    # A vmap, not a broadcast of every leaf: Warp's data has fields a vmap leaves unbatched.
    state = jax.jit(jax.vmap(lambda _: floor.start()))(jnp.arange(num_envs))
    return self._rollout("floor", num_envs, floor_rollout(floor, num_envs, self.cfg.steps), state)

  def _part_a(self, num_envs: int) -> Result:
    s = self._reset(self._keys(num_envs))
    return self._rollout("a", num_envs, walls_physics_rollout(self.env, num_envs, self.cfg.steps),
                         Physics(data=s.data, layout=s.info.layout))

  def _part_b(self, num_envs: int) -> Result:
    return self._rollout("b", num_envs, env_step_rollout(self.env, num_envs, self.cfg.steps),
                         self._reset(self._keys(num_envs)))

  def _part_c(self, num_envs: int) -> Result:
    tcfg = train_config(self.cfg, num_envs)
    trainer = make_train(tcfg)
    t = time.perf_counter()
    state = jax.block_until_ready(jax.jit(trainer.init)(jax.random.PRNGKey(self.cfg.seed)))
    init_s = time.perf_counter() - t
    timing, _ = measure(trainer.update, state, self.cfg.reps,
                        profile_dir=self._profile_dir("c", num_envs), label="hrl_update",
                        lock_path=self.cfg.timing_lock)
    return Result("c", num_envs, tcfg.steps_per_update, self.substeps, timing,
                  note=f"one call = one update: {num_envs} envs x {tcfg.unroll_length} steps "
                       f"({tcfg.blocks_per_rollout} HL blocks of k={tcfg.k}), then the HL and LL "
                       f"PPO updates; jitted Trainer.init beforehand (compile and run) "
                       f"{init_s:.3g} s, not counted")

  def population(self, size: int, num_envs: int) -> PopulationRow:
    """Measures (c) for a population of `size` members of `num_envs` envs each."""
    tcfg = train_config(self.cfg, num_envs, members=size)
    pop = Population(make_train(tcfg), size)
    t = time.perf_counter()
    state = jax.block_until_ready(jax.jit(pop.init)(member_keys(tcfg.member_seeds)))
    init_s = time.perf_counter() - t
    timing, _ = measure(pop.update, state, self.cfg.reps,
                        profile_dir=self._profile_dir(f"c-p{size}", num_envs),
                        label="population_update", lock_path=self.cfg.timing_lock)
    note = (f"one call = one update of every member: {size} x {num_envs} envs x "
            f"{tcfg.unroll_length} steps; jitted Population.init beforehand (compile and run) "
            f"{init_s:.3g} s, not counted")
    return PopulationRow(size, Result("c", num_envs, size * tcfg.steps_per_update,
                                      self.substeps, timing, note=note),
                         peak_bytes=device_memory("peak_bytes_in_use"))

  def _part_d(self, num_envs: int) -> Result:
    tcfg = train_config(self.cfg, num_envs)
    brax_env = BraxCorridor(self.env)
    run = run_brax_ppo(brax_env, brax_kwargs(tcfg), self.cfg.reps,
                       self.cfg.brax_updates_per_epoch, lock_path=self.cfg.timing_lock)
    wall = float(np.median(run.wall_between_s))
    ours = ll_size_note(tcfg, self.env)
    net = tcfg.net
    note = (f"one call = one Brax training epoch of {self.cfg.brax_updates_per_epoch} update(s) "
            f"of {num_envs} envs x {tcfg.unroll_length} steps; median host wall time between "
            f"progress callbacks {wall:.3g} s; whole train() call {run.total_s:.3g} s"
            + ("; the epoch compiled twice (argument types changed)" if run.recompiled else "")
            + f". Networks: Brax flat MLPs on the {brax_env.observation_size}-d concat(rays, "
            f"proprio, pos, heading), policy {net.head_hidden} ({run.policy_params:,} params), "
            f"value {net.head_hidden} ({run.value_params:,}); our LL: ray stream "
            f"{net.ray_hidden} + body stream {net.body_hidden} joined into head "
            f"{net.head_hidden}, {ours}; our HL adds a "
            f"minimap CNN {net.conv_features} + MLP {net.hl_hidden}")
    return Result("d", num_envs, run.env_steps_per_epoch, self.substeps, run.timing, note=note)


def device_memory(stat: str) -> int | None:
  """`stat` ('peak_bytes_in_use', 'bytes_limit', ...) of `jax.devices()[0].memory_stats()`, in
  bytes; None where the backend reports none (CPU)."""
  stats = jax.devices()[0].memory_stats()
  return None if not stats or stat not in stats else int(stats[stat])


def search_population(run: Callable[[int], PopulationRow], fitted: int, limit: int,
                      num_envs: int) -> Iterator[PopulationRow | PopulationSearch]:
  """Runs `run(P)` at P doubling from twice `fitted` (the largest P that ran already, 0 for
  none: from 1) while P <= `limit`, until a row fails (out of device memory, say).

  Yields:
    Each row as it is measured, then the search's outcome.
  """
  largest, size = fitted or None, max(1, 2 * fitted)
  while size <= limit:
    row = run(size)
    yield row
    if row.result.timing is None:
      yield PopulationSearch(num_envs, largest, size, f"P = {size} {row.result.skipped}",
                             device_memory("bytes_limit"))
      return
    largest, size = size, 2 * size
  yield PopulationSearch(num_envs, largest, size,
                         f"P = {size} is past the search's limit {limit}",
                         device_memory("bytes_limit"))


def ll_size_note(cfg: TrainConfig, env: CorridorEnv) -> str:
  """'policy N params, value M' of our LL's networks (shapes only, nothing is computed)."""
  actor = make_actor(cfg, env.action_size)
  key = jax.random.PRNGKey(0)
  try:
    obs = jax.eval_shape(env.reset, key).obs
    inp = jax.eval_shape(lambda o: actor.ll_input(o, jnp.zeros((), jnp.int32)), obs)
    nets = jax.eval_shape(actor.low.init, key, inp).nets
  except (AttributeError, TypeError) as e:  # the agent's API moved: the figure is only a note
    return f"parameter counts unavailable ({type(e).__name__}: {e})"
  return f"policy {n_params(nets.policy):,} params, value {n_params(nets.value):,}"


def make_meta(cfg: BenchConfig, date: str) -> Meta:
  """Where and how this run measures."""
  tcfg = train_config(cfg, cfg.num_envs[0])
  config = dict(bench=dataclasses.asdict(cfg),
                train=dict(k=tcfg.k, blocks_per_rollout=tcfg.blocks_per_rollout,
                           unroll_length=tcfg.unroll_length, hl=dataclasses.asdict(tcfg.hl),
                           ll=dataclasses.asdict(tcfg.ll), net=dataclasses.asdict(tcfg.net)),
                env=dataclasses.asdict(tcfg.env), n_substeps=tcfg.env.n_substeps)
  return Meta(date=date, backend=jax.default_backend(), device_kind=jax.devices()[0].device_kind,
              device_count=jax.device_count(), versions=host.versions(), body=cfg.body,
              config=config, notes=_notes(cfg, tcfg))


def _notes(cfg: BenchConfig, tcfg: TrainConfig) -> tuple[str, ...]:
  """What is timed and how, for the markdown's notes."""
  notes = (
      "every figure is env steps per second (one env step = one control step of "
      f"{tcfg.env.control_dt} s = {tcfg.env.n_substeps} physics steps) at the median of the timed "
      "calls; compilation and two warm-up calls are excluded",
      "floor, (a), (b): jitted vmap over envs + lax.scan of `steps` env steps with uniform random "
      "actions; floor is the walker alone on a plane, (a) CorridorEnv.physics_step (walls, "
      "contacts, substeps), (b) CorridorEnv.step (the same physics plus rays, minimap, rewards, "
      "auto-reset)",
      "(c): make_train(TrainConfig(...)).update"
      + (" (of every population member, see below)" if cfg.measures_populations else "")
      + " jitted, the state donated; one call = one update = steps_per_update env steps: the "
      "hierarchical rollout, then the LL and the HL PPO updates",
      "(d): Brax's ppo.train (brax.training.agents.ppo.train) on our env batched with our own "
      "auto-reset (wrap_env=False: every new episode draws a new layout), with our LL's num_envs, "
      "unroll_length, num_minibatches, update epochs, head widths and PPO constants; one train() "
      f"call runs 2 warm-up + {cfg.reps} timed jitted training epochs with evaluation off "
      "(run_evals=False: no eval steps anywhere); each epoch is timed by Brax itself "
      "(training/sps reported to progress_fn: wall time around the epoch call, ended by "
      "block_until_ready; Brax's host work between epochs is outside it, see the wall time "
      "between callbacks in the row's note); Brax's pmap of the epoch is compiled ahead of time "
      "on its first call, so its compile is timed alone and its memory analysed; "
      "jax.device_put_replicated (gone since jax 0.10) is shimmed with a jax.device_put onto a "
      "one-axis mesh during the call",
      "compile s: lowering and compiling the timed function alone (setup compiles such as the "
      "resets, Trainer.init and Brax's reset are not counted); memory: XLA memory analysis of "
      "that compiled call (arguments + outputs - aliased + temporaries)",
      f"targets apply on one GPU at >= {TARGET_MIN_ENVS} envs; elsewhere they are information",
      f"host load average over the minute before the start: {os.getloadavg()[0]:.1f} on "
      f"{os.cpu_count()} CPUs (above 1 per CPU, other processes competed for the CPUs)")
  if cfg.measures_populations:
    notes += (
        "(c) of populations: Population(make_train(TrainConfig(seeds=(seed, ..., seed + P - 1))),"
        " P).update jitted, the state donated, timed like the parts; it replaces the "
        "single-trainer (c) row; env steps/s are over all members (P x E x unroll_length env "
        "steps per call), per member that over P; XLA MiB / member: the memory analysis of "
        "the compiled update over P; peak MiB: jax.devices()[0].memory_stats()"
        "['peak_bytes_in_use'] after the row's timed calls, the process's peak so far (rows run "
        "in increasing P, so it is the row's own unless an earlier row or part peaked higher; "
        f"'-': not reported on this backend, {jax.default_backend()}, where memory_stats() is "
        "None)",)
  if cfg.population_search:
    notes += (f"population search: P doubled up to {cfg.population_search} at each E until a "
              "row failed; 'jax may use' is memory_stats()['bytes_limit'] (the share "
              "XLA_PYTHON_CLIENT_MEM_FRACTION gives this process, 0.75 of the card by default)",)
  if cfg.timing_lock:
    notes += (f"the timed calls held the lock {cfg.timing_lock}, shared with other benchmark "
              "processes on this device: none timed at the same time, but they may have "
              "compiled (host CPU) or set up meanwhile",)
  cache = getattr(jax.config, "jax_compilation_cache_dir", None)
  if cache:
    notes += (f"jax's persistent compilation cache was on ({cache}): a compile time may be the "
              "time to load a cached executable",)
  return notes


def _summary(r: Result) -> str:
  if r.timing is None:
    return f"skipped: {r.skipped}"
  return (f"{r.env_steps_per_s:,.0f} env steps/s ({r.physics_steps_per_s:,.0f} physics steps/s), "
          f"{r.timing.median_s:.3g} s per call, compile {r.timing.compile_s:.3g} s"
          + (" (recompiled once: carry types drifted)" if r.timing.recompiled else ""))


def main(argv: list[str] | None = None) -> int:
  """Parses flags, measures, writes results; returns the exit status (2 on bad input, 1 if a
  part failed)."""
  try:
    cfg = parse_flags(lambda: tyro.cli(BenchConfig, args=argv, description=(
        "Throughput of the walls-corridor physics, env step, HRL training step and Brax's "
        "PPO.")))
    cfg = cfg.resolved(jax.default_backend())
    validate(cfg)
  except (UserError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return 2
  t0 = time.perf_counter()
  log = lambda msg: print(f"[bench {time.perf_counter() - t0:7.1f}s] {msg}", file=sys.stderr,
                          flush=True)
  date = datetime.datetime.now().strftime("%Y-%m-%dT%H%M")
  meta = make_meta(cfg, date)
  prefix = cfg.out or report.default_prefix(cfg.body, meta.device_kind, date)
  log(f"{cfg.body} on {meta.device_kind} ({meta.backend}); envs {cfg.num_envs}; parts "
      f"{' '.join(cfg.ordered_parts)}; arena {cfg.arena}; {cfg.steps} steps per rollout call; "
      f"{cfg.reps} timed calls")
  bench = Bench(cfg)
  results: list[Result] = []
  rows: list[PopulationRow] = []
  searches: list[PopulationSearch] = []
  for n in cfg.num_envs:
    for part in cfg.ordered_parts:
      if part == "c" and cfg.measures_populations:
        for item in _populations(bench, n, log):
          (searches if isinstance(item, PopulationSearch) else rows).append(item)
          paths = report.write(prefix, meta, results, rows, searches)
        continue
      log(f"{PART_LABELS[part]}, {n} envs: compiling, warming up, timing")
      results.append(_run_part(bench, part, n))
      log(f"  {_summary(results[-1])}")
      paths = report.write(prefix, meta, results, rows, searches)
  print(report.markdown(meta, results, rows, searches), end="")
  print(f"wrote {paths[0]} and {paths[1]}")
  scaled = _scaling(bench, prefix, meta.backend, log) if cfg.devices else []
  failed = any_failed(results, rows, searches)
  return 1 if failed or any(r.many.skipped or r.one.skipped for r in scaled) else 0


def _scaling(bench: Bench, prefix: str, backend: str,
             log: Callable[[str], None]) -> list[scaling.ScalingRow]:
  """The `--devices` rows at every num_envs, written after each and printed at the end."""
  base = report.stem(prefix)
  out = []
  for n in bench.cfg.num_envs:
    log(f"{PART_LABELS['c']} at {n} envs over {bench.cfg.devices} device(s), and one device at "
        f"{n // bench.cfg.devices}: compiling, warming up, timing")
    try:
      out.append(scaling.row(bench, bench.cfg.devices, n))
    except Exception as e:  # noqa: BLE001: as in `_run_part`
      skipped = Result("c", n, 0, bench.substeps, skipped=_failure(e))
      out.append(scaling.ScalingRow(bench.cfg.devices, skipped, skipped))
    path = scaling.write(base, out, backend)
  print("\n".join(scaling.lines(out, backend)))
  print(f"wrote {path}")
  return out


def any_failed(results: list[Result], rows: list[PopulationRow],
               searches: list[PopulationSearch]) -> bool:
  """Whether a part or a population row failed, other than the row that ended a search."""
  ends = {(s.num_envs, s.next_size) for s in searches}
  return any(r.skipped for r in results) or any(
      r.result.skipped and (r.result.num_envs, r.size) not in ends for r in rows)


def _populations(bench: Bench, num_envs: int,
                 log: Callable[[str], None]) -> Iterator[PopulationRow | PopulationSearch]:
  """The population rows of (c) at `num_envs` envs per member, each logged; then, if asked,
  the search's rows and its outcome (see `search_population`)."""
  def run(size: int) -> PopulationRow:
    log(f"{PART_LABELS['c']}, population of {size} x {num_envs} envs: compiling, warming up, "
        "timing")
    row = _run_population(bench, size, num_envs)
    per_member = row.per_member_steps_per_s
    log(f"  {_summary(row.result)}" + ("" if per_member is None else
                                       f"; {per_member:,.0f} env steps/s per member"))
    return row

  fitted = 0
  for size in bench.cfg.ordered_populations:
    row = run(size)
    yield row
    fitted = size if row.result.timing is not None else fitted
  if bench.cfg.population_search:
    yield from search_population(run, fitted, bench.cfg.population_search, num_envs)


def _run_part(bench: Bench, part: str, num_envs: int) -> Result:
  """`bench.run`, except that a part which raises (out of memory at a large size, say) comes
  back as a skipped result, its traceback on stderr, so that the other parts still run."""
  try:
    return bench.run(part, num_envs)
  except Exception as e:  # noqa: BLE001: any failure of one part must not lose the others
    return Result(part, num_envs, 0, bench.substeps, skipped=_failure(e))


def _run_population(bench: Bench, size: int, num_envs: int) -> PopulationRow:
  """`bench.population`, a failure coming back as a skipped row (as in `_run_part`)."""
  try:
    return bench.population(size, num_envs)
  except Exception as e:  # noqa: BLE001: as in `_run_part`
    return PopulationRow(size, Result("c", num_envs, 0, bench.substeps, skipped=_failure(e)))


def _failure(e: Exception) -> str:
  """'failed: <type>: <first line>' of the exception being handled; its traceback to stderr."""
  traceback.print_exc()
  first = (str(e).strip().splitlines() or [""])[0][:200]
  return f"failed: {type(e).__name__}: {first}"
