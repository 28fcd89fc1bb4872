"""`python -m hrljax.bench`: measures the parts in one process and writes results/.

Runs, for each number of envs and each selected part, compile, two warm-up calls and the timed
calls (see `hrljax.bench.timing`), writing the JSON and markdown after every part so that a run
cut short keeps what it measured; prints the table with the ratios at the end.
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import os
import sys
import time

import jax
import tyro

from hrljax.bench import report
from hrljax.bench.brax_peer import flat_obs, run_brax_ppo
from hrljax.bench.config import PART_LABELS, BenchConfig
from hrljax.bench.floor import FloorEnv
from hrljax.bench.report import Meta, Result
from hrljax.bench.rollouts import (Physics, env_step_rollout, first_carry, floor_rollout,
                                   walls_physics_rollout)
from hrljax.bench.timing import Timing, measure
from hrljax.envs import make_config, make_env
from hrljax.hrl.config import TrainConfig

_PACKAGES = ("jax", "jaxlib", "jax-cuda12-plugin", "jax-cuda13-plugin", "mujoco", "mujoco-mjx",
             "brax", "flax", "optax")


def train_config(cfg: BenchConfig, num_envs: int) -> TrainConfig:
  """The training config of (c) and (d) at `num_envs`; its env is the one every part steps."""
  return TrainConfig(body=cfg.body, num_envs=num_envs, seed=cfg.seed,
                     env=make_config(cfg.arena))


def validate(cfg: BenchConfig) -> None:
  """Raises ValueError with a one-line message on bad input (`cfg` resolved)."""
  cfg.validate()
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
    self.env_cfg = make_config(cfg.arena)
    self.env = make_env(cfg.body, config=self.env_cfg)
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
                        label=part)
    return Result(part, num_envs, num_envs * self.cfg.steps, self.substeps, timing)

  def _part_floor(self, num_envs: int) -> Result:
    floor = FloorEnv(self.env_cfg, self.env.walker)
    d0 = floor.start()
    state = jax.tree.map(lambda x: jax.numpy.broadcast_to(x, (num_envs,) + x.shape), d0)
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
    try:
      from hrljax.hrl.train import make_train
    except ImportError as e:
      return Result("c", num_envs, tcfg.steps_per_update, self.substeps,
                    skipped=f"hrljax.hrl.train is not importable yet ({e})")
    trainer = make_train(tcfg)
    state = trainer.init(jax.random.PRNGKey(self.cfg.seed))
    timing, _ = measure(trainer.update, state, self.cfg.reps,
                        profile_dir=self._profile_dir("c", num_envs), label="hrl_update")
    return Result("c", num_envs, tcfg.steps_per_update, self.substeps, timing,
                  note=f"one call = one update: {num_envs} envs x {tcfg.unroll_length} steps, "
                       "then the HL and LL PPO updates")

  def _part_d(self, num_envs: int) -> Result:
    tcfg = train_config(self.cfg, num_envs)
    run = run_brax_ppo(self.env, tcfg, self.cfg.reps, self.cfg.brax_updates_per_epoch)
    timing = Timing(compile_s=run.compile_s, times_s=run.timed_s, memory=None)
    wall = sorted(run.wall_between_s)[len(run.wall_between_s) // 2]
    obs_size = int(flat_obs(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs).shape[0])
    net = tcfg.net
    note = (f"one call = one Brax training epoch of {self.cfg.brax_updates_per_epoch} update(s) of "
            f"{num_envs} envs x {tcfg.unroll_length} steps, timed by Brax (training/sps, "
            f"evaluation off); median host wall time between progress callbacks {wall:.3g} s; "
            f"compile s = first epoch minus the median; memory not available (compiled inside "
            f"brax); whole train() call {run.total_s:.3g} s. Networks: Brax flat MLPs on the "
            f"{obs_size}-d concat(rays, proprio, pos, heading), policy {net.head_hidden} "
            f"({run.policy_params:,} params), value {net.head_hidden} ({run.value_params:,} "
            f"params); our LL: ray stream {net.ray_hidden} + body stream {net.body_hidden} "
            f"joined into head {net.head_hidden}; our HL adds a minimap CNN "
            f"{net.conv_features} + MLP {net.hl_hidden}")
    return Result("d", num_envs, run.env_steps_per_epoch, self.substeps, timing, note=note)


def _versions() -> dict[str, str]:
  out = {}
  for name in _PACKAGES:
    try:
      out[name] = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
      pass
  return out


def make_meta(cfg: BenchConfig, date: str) -> Meta:
  """Where and how this run measures."""
  tcfg = train_config(cfg, cfg.num_envs[0])
  config = dict(bench=dataclasses.asdict(cfg),
                train=dict(k=tcfg.k, blocks_per_rollout=tcfg.blocks_per_rollout,
                           unroll_length=tcfg.unroll_length, hl=dataclasses.asdict(tcfg.hl),
                           ll=dataclasses.asdict(tcfg.ll), net=dataclasses.asdict(tcfg.net)),
                env=dataclasses.asdict(tcfg.env), n_substeps=tcfg.env.n_substeps)
  notes = ("every figure is env steps per second (one env step = one control step of "
           f"{tcfg.env.control_dt} s = {tcfg.env.n_substeps} physics steps) at the median of the "
           "timed calls; compilation and two warm-up calls are excluded",
           "floor, (a), (b): jitted vmap over envs + lax.scan of `steps` env steps with uniform "
           "random actions; (a) is CorridorEnv.physics_step, (b) is CorridorEnv.step (rays, "
           "minimap, rewards, auto-reset)",
           "memory: XLA memory analysis of the compiled call (arguments + outputs - aliased + "
           "temporaries)")
  return Meta(date=date, backend=jax.default_backend(), device_kind=jax.devices()[0].device_kind,
              device_count=jax.device_count(), versions=_versions(), body=cfg.body,
              config=config, notes=notes)


def _summary(r: Result) -> str:
  if r.timing is None:
    return f"skipped: {r.skipped}"
  return (f"{r.env_steps_per_s:,.0f} env steps/s ({r.physics_steps_per_s:,.0f} physics steps/s), "
          f"{r.timing.median_s:.3g} s per call, compile {r.timing.compile_s:.3g} s"
          + (" (recompiled once: carry types drifted)" if r.timing.recompiled else ""))


def main(argv: list[str] | None = None) -> int:
  """Parses flags, measures, writes results; returns the exit status (2 on bad input)."""
  cfg = tyro.cli(BenchConfig, args=argv, description=(
      "Throughput of the walls-corridor physics, env step, HRL training step and Brax's PPO."))
  cfg = cfg.resolved(jax.default_backend())
  try:
    validate(cfg)
  except ValueError as e:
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
  for n in cfg.num_envs:
    for part in cfg.ordered_parts:
      log(f"{PART_LABELS[part]}, {n} envs: compiling, warming up, timing")
      results.append(bench.run(part, n))
      log(f"  {_summary(results[-1])}")
      paths = report.write(prefix, meta, results)
  print(report.markdown(meta, results), end="")
  print(f"wrote {paths[0]} and {paths[1]}")
  return 0
