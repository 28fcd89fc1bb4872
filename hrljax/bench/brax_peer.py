"""(d): Brax's PPO trainer on our walls corridor, the peer a user would pick instead of ours.

Two things make Brax 0.14.2's `ppo.train` run here, both kept inside the benchmark:
- `device_put_replicated_shim`: `train` calls `jax.device_put_replicated`, which jax 0.10
  removed (AttributeError as shipped). The shim puts it back for the duration of the call only,
  replicating with `jax.device_put` of a stacked array onto a one-axis device mesh.
- `BraxCorridor`: Brax's own AutoResetWrapper restores the episode's first state and would never
  draw a new layout, so Brax gets our env already batched (vmap over `CorridorEnv`) with our own
  auto-reset `env.step`, and `train` runs with `wrap_env=False`: (b), (c) and (d) step the same
  env, rays and minimap included.

Timing (`run_brax_ppo`): one `train` call runs `WARMUP_EPOCHS + reps` jitted training epochs of
`updates_per_epoch` PPO updates each (a rollout of num_envs x unroll_length steps, then
update_epochs x num_minibatches SGD steps), evaluation off (`run_evals=False`, no initial eval),
and calls `progress_fn` after each with Brax's own epoch time (`training/sps`: wall time around
the epoch call, ended by `block_until_ready`). The first two epochs are the warm-up, the rest
the timed repetitions. `compile_ahead` makes Brax's pmap of the epoch compile ahead of time on
its first call, so its compile is timed alone and its memory analysed, and a later epoch can
never recompile silently.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import time
from typing import Any, Callable, Iterator, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from hrljax.bench.timing import MemoryStats, Timing, exclusive, memory_stats
from hrljax.envs.corridor import CorridorEnv, Obs
from hrljax.hrl.config import TrainConfig

BRAX_PMAP_AXIS = "i"
"""The axis name of Brax PPO's pmaps (`brax.training.agents.ppo.train._PMAP_AXIS_NAME`)."""

BRAX_EPOCH_FN = "training_epoch"
"""The name of the function `ppo.train` pmaps into one jitted training epoch."""

WARMUP_EPOCHS = 2
"""Epochs run before the timed ones, as `measure`'s two warm-up calls (the first compiles)."""


def device_put_replicated(x: Any, devices: Sequence[jax.Device],
                          axis_name: str = BRAX_PMAP_AXIS) -> Any:
  """Every leaf of `x` stacked `len(devices)` times along a new leading axis, shard i on
  `devices[i]`: what jax's removed `device_put_replicated` returned.

  The replicas are sharded over a one-axis mesh named `axis_name`; named like the axis of the
  `pmap` that consumes them, they carry the sharding that pmap's outputs have, so its second
  call does not compile again.
  """
  sharding = NamedSharding(Mesh(np.array(devices), (axis_name,)), PartitionSpec(axis_name))

  def put(leaf):
    leaf = jnp.asarray(leaf)
    return jax.device_put(jnp.broadcast_to(leaf, (len(devices),) + leaf.shape), sharding)

  return jax.tree.map(put, x)


@contextlib.contextmanager
def device_put_replicated_shim() -> Iterator[None]:
  """Installs `jax.device_put_replicated` for the block, if jax lacks it, and removes it after."""
  if hasattr(jax, "device_put_replicated"):
    yield
    return
  jax.device_put_replicated = device_put_replicated
  try:
    yield
  finally:
    del jax.device_put_replicated


def flat_obs(obs: Obs) -> jax.Array:
  """(..., n_rays + P + 3): rays, proprioception, position and heading, concatenated."""
  return jnp.concatenate([obs.rays, obs.proprio, obs.pos, obs.heading[..., None]], axis=-1)


def _brax_state(state) -> BraxState:
  """Our batched corridor `State` as Brax's, carrying ours as the pipeline state."""
  f32 = lambda x: x.astype(jnp.float32)
  info = {"truncation": f32(state.info.truncated), "episode_done": f32(state.done),
          "episode_metrics": {}, "steps": f32(state.info.step)}
  return BraxState(pipeline_state=state, obs=flat_obs(state.obs), reward=state.reward,
                   done=f32(state.done), metrics={}, info=info)


class BraxCorridor(BraxEnv):
  """`CorridorEnv` as a batched Brax env: `reset(keys (B, 2))`, `step(state, actions (B, A))`.

  Steps use our `env.step`, whose auto-reset draws a new layout for every new episode.
  """

  def __init__(self, env: CorridorEnv):
    self.env = env
    obs = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
    self._obs_size = int(sum(np.prod(x.shape, dtype=int) for x in
                             (obs.rays, obs.proprio, obs.pos)) + 1)

  def reset(self, rng: jax.Array) -> BraxState:
    return _brax_state(jax.vmap(self.env.reset)(rng))

  def step(self, state: BraxState, action: jax.Array) -> BraxState:
    return _brax_state(jax.vmap(self.env.step)(state.pipeline_state, action))

  @property
  def observation_size(self) -> int:
    return self._obs_size

  @property
  def action_size(self) -> int:
    return self.env.action_size

  @property
  def backend(self) -> str:
    return "mjx"


class _NoEvalEnv(BraxEnv):
  """Stands in for the eval env: `train` builds its evaluator (which jits a reset) even with
  evaluation off; this one's reset costs nothing, so setup does not compile the env twice more."""

  def __init__(self, like: BraxCorridor):
    self._like = like

  def reset(self, rng: jax.Array) -> BraxState:
    zeros = jnp.zeros(rng.shape[:1])
    return BraxState(pipeline_state=None, obs=jnp.zeros(rng.shape[:1] +
                                                        (self._like.observation_size,)),
                     reward=zeros, done=zeros, metrics={}, info={})

  def step(self, state: BraxState, action: jax.Array) -> BraxState:
    raise NotImplementedError("evaluation is off in the benchmark")

  @property
  def observation_size(self) -> int:
    return self._like.observation_size

  @property
  def action_size(self) -> int:
    return self._like.action_size

  @property
  def backend(self) -> str:
    return "mjx"


class AheadOfTime:
  """A pmapped function compiled on its first call, the compile timed alone, and called
  through its executable after: a change of argument types can then never recompile it
  silently (it compiles once more and says so in `recompiled`). `before_first_run` is called
  between the compile and the first run.

  Attributes:
    compile_s: seconds of lowering and compiling (both compiles if the types changed).
    memory: the executable's memory analysis; None before the first call or where the backend
      has none.
    recompiled: whether the arguments' types changed after the first call.
  """

  def __init__(self, pmapped: Callable[..., Any],
               before_first_run: Callable[[], Any] | None = None):
    self._pmapped = pmapped
    self._before_first_run = before_first_run
    self._compiled = None
    self.compile_s = 0.0
    self.memory: MemoryStats | None = None
    self.recompiled = False

  def _compile(self, args: tuple) -> None:
    t = time.perf_counter()
    self._compiled = self._pmapped.lower(*args).compile()
    self.compile_s += time.perf_counter() - t
    self.memory = memory_stats(self._compiled)

  def __call__(self, *args):
    if self._compiled is None:
      self._compile(args)
      if self._before_first_run is not None:
        self._before_first_run()
    try:
      return self._compiled(*args)
    except (TypeError, ValueError):  # the arguments' types or shardings differ from the first
      self._compile(args)
      self.recompiled = True
      return self._compiled(*args)


@contextlib.contextmanager
def compile_ahead(before_first_run: Callable[[], Any] | None = None,
                  fn_name: str = BRAX_EPOCH_FN) -> Iterator[list[AheadOfTime]]:
  """While open, `jax.pmap` of a function named `fn_name` returns an `AheadOfTime` of it (every
  other pmap is left as it is); yields the list of those made, in order."""
  real_pmap = jax.pmap
  made: list[AheadOfTime] = []

  def pmap(fun, *args, **kwargs):
    pmapped = real_pmap(fun, *args, **kwargs)
    if getattr(fun, "__name__", None) != fn_name:
      return pmapped
    made.append(AheadOfTime(pmapped, before_first_run))
    return made[-1]

  jax.pmap = pmap
  try:
    yield made
  finally:
    jax.pmap = real_pmap


@dataclasses.dataclass(frozen=True)
class BraxRun:
  """What one Brax training run measured.

  Attributes:
    epoch_s: Brax's own seconds of every epoch (`training/sps`), warm-up ones first; the first
      includes the compile.
    wall_between_s: host wall-clock seconds between consecutive progress callbacks (epoch
      plus Brax's host work between epochs), from the first timed epoch on.
    env_steps_per_epoch: env steps of one epoch.
    compile_s: seconds of lowering and compiling the training epoch, timed alone.
    memory: the compiled training epoch's memory analysis (None where the backend has none).
    recompiled: whether the epoch compiled a second time (its arguments' types changed).
    total_s: wall-clock seconds of the whole `train` call, setup and compilation included.
    policy_params: parameters of Brax's policy network.
    value_params: parameters of Brax's value network.
  """

  epoch_s: tuple[float, ...]
  wall_between_s: tuple[float, ...]
  env_steps_per_epoch: int
  compile_s: float
  memory: MemoryStats | None
  recompiled: bool
  total_s: float
  policy_params: int
  value_params: int

  @property
  def timed_s(self) -> tuple[float, ...]:
    """Epoch seconds after the warm-up epochs."""
    return self.epoch_s[WARMUP_EPOCHS:]

  @property
  def timing(self) -> Timing:
    """The run as a `Timing` of the timed epochs."""
    return Timing(compile_s=self.compile_s, times_s=self.timed_s, memory=self.memory,
                  recompiled=self.recompiled)


def n_params(tree: Any) -> int:
  """Number of scalars in the leaves of `tree`."""
  return int(sum(np.size(x) for x in jax.tree.leaves(tree)))


def brax_kwargs(cfg: TrainConfig) -> dict[str, Any]:
  """`ppo.train` arguments matching our LL's PPO (`cfg.ll`), rollout and network widths."""
  from brax.training.agents.ppo import networks as ppo_networks
  p = cfg.ll
  return dict(
      num_envs=cfg.num_envs, unroll_length=cfg.unroll_length,
      num_minibatches=p.num_minibatches, batch_size=cfg.num_envs // p.num_minibatches,
      num_updates_per_batch=p.update_epochs, learning_rate=p.learning_rate,
      entropy_cost=p.entropy_cost, discounting=p.discount, gae_lambda=p.gae_lambda,
      clipping_epsilon=p.clip_eps, vf_loss_coefficient=p.value_cost,
      max_grad_norm=p.max_grad_norm, reward_scaling=p.reward_scale,
      normalize_advantage=p.normalize_advantage, normalize_observations=True,
      episode_length=cfg.env.time_limit, seed=cfg.seed,
      network_factory=functools.partial(ppo_networks.make_ppo_networks,
                                        policy_hidden_layer_sizes=cfg.net.head_hidden,
                                        value_hidden_layer_sizes=cfg.net.head_hidden))


def env_steps_per_update(kwargs: dict[str, Any]) -> int:
  """Env steps of one Brax training step (one PPO update) under `ppo.train` arguments."""
  return kwargs["batch_size"] * kwargs["num_minibatches"] * kwargs["unroll_length"]


def run_brax_ppo(brax_env: BraxEnv, kwargs: dict[str, Any], timed_epochs: int,
                 updates_per_epoch: int = 1, lock_path: str | None = None) -> BraxRun:
  """Trains Brax's PPO on the batched `brax_env` for `WARMUP_EPOCHS + timed_epochs` epochs of
  `updates_per_epoch` updates each, evaluation off, and times them.

  Args:
    brax_env: a batched env (`reset(keys (B, 2))`), used as it is (`wrap_env=False`).
    kwargs: the other arguments of `ppo.train` (see `brax_kwargs`).
    timed_epochs: epochs timed after the warm-up ones.
    updates_per_epoch: PPO updates in one jitted epoch.
    lock_path: if set, every epoch runs holding `exclusive(lock_path)` (taken after the
      epoch's compile, released when `train` returns).
  """
  from brax.training.agents.ppo import train as ppo
  epochs = WARMUP_EPOCHS + timed_epochs
  steps_per_epoch = updates_per_epoch * env_steps_per_update(kwargs)
  epoch_s, stamps = [], []

  def progress(step: int, metrics: dict[str, Any]) -> None:
    stamps.append(time.perf_counter())
    epoch_s.append(steps_per_epoch / float(metrics["training/sps"]))

  t = time.perf_counter()
  with contextlib.ExitStack() as timed, device_put_replicated_shim(), compile_ahead(
      lambda: timed.enter_context(exclusive(lock_path))) as epochs_made:
    # num_evals = epochs + 1: Brax runs num_evals - 1 epochs of
    # ceil(num_timesteps / ((num_evals - 1) * env steps per update)) updates each.
    _, params, _ = ppo.train(
        environment=brax_env, eval_env=_NoEvalEnv(brax_env), num_eval_envs=1,
        wrap_env=False, run_evals=False, max_devices_per_host=1,
        num_timesteps=epochs * steps_per_epoch, num_evals=epochs + 1, progress_fn=progress,
        **kwargs)
  total_s = time.perf_counter() - t
  if len(epochs_made) != 1 or len(epoch_s) != epochs:
    raise RuntimeError(f"expected one {BRAX_EPOCH_FN} pmap and {epochs} epochs from Brax's "
                       f"ppo.train, got {len(epochs_made)} and {len(epoch_s)}")
  epoch = epochs_made[0]
  between = np.diff(stamps)[WARMUP_EPOCHS - 1:]
  return BraxRun(epoch_s=tuple(epoch_s), wall_between_s=tuple(float(x) for x in between),
                 env_steps_per_epoch=steps_per_epoch, compile_s=epoch.compile_s,
                 memory=epoch.memory, recompiled=epoch.recompiled, total_s=total_s,
                 policy_params=n_params(params[1]), value_params=n_params(params[2]))
