"""(d): Brax's PPO trainer on our walls corridor, the peer a user would pick instead of ours.

Two things make Brax 0.14.2's `ppo.train` run here, both kept inside the benchmark:
- `device_put_replicated_shim`: `train` calls `jax.device_put_replicated`, which jax 0.10
  removed (AttributeError as shipped). The shim puts it back for the duration of the call only,
  replicating with `jax.device_put` of a stacked array onto a one-axis device mesh.
- `BraxCorridor`: Brax's own AutoResetWrapper restores the episode's first state and would never
  draw a new layout, so Brax gets our env already batched (vmap over `CorridorEnv`) with our own
  auto-reset `env.step`, and `train` runs with `wrap_env=False`: (c) and (d) step the same work.

Timing: `train` runs `epochs` jitted training epochs of `updates_per_epoch` PPO updates each
(rollout of num_envs x unroll_length steps, then update_epochs x num_minibatches SGD steps) and
calls `progress_fn` after each with Brax's own epoch time (`training/sps`, measured around the
epoch call with `block_until_ready`, evaluation off). The first epoch includes compilation; the
first two are warm-up and the rest are the timed repetitions.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import time
from typing import Any, Iterator, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env as BraxEnv
from brax.envs.base import State as BraxState
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from hrljax.envs.corridor import CorridorEnv, Obs
from hrljax.hrl.config import TrainConfig

BRAX_PMAP_AXIS = "i"
"""The axis name of Brax PPO's pmaps (`brax.training.agents.ppo.train._PMAP_AXIS_NAME`)."""

WARMUP_EPOCHS = 2
"""Epochs run before the timed ones (the first compiles; the second may compile again)."""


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


@dataclasses.dataclass(frozen=True)
class BraxRun:
  """What one Brax training run measured.

  Attributes:
    epoch_s: Brax's own seconds of every epoch, warm-up ones first.
    wall_between_s: host wall-clock seconds between consecutive progress callbacks (epoch
      plus Brax's host work between epochs), from the first timed epoch on.
    env_steps_per_epoch: env steps of one epoch.
    total_s: wall-clock seconds of the whole `train` call, setup and compilation included.
    policy_params: parameters of Brax's policy network.
    value_params: parameters of Brax's value network.
  """

  epoch_s: tuple[float, ...]
  wall_between_s: tuple[float, ...]
  env_steps_per_epoch: int
  total_s: float
  policy_params: int
  value_params: int

  @property
  def timed_s(self) -> tuple[float, ...]:
    """Epoch seconds after the warm-up epochs."""
    return self.epoch_s[WARMUP_EPOCHS:]

  @property
  def compile_s(self) -> float:
    """First epoch minus the median timed one: compilation and first-call overhead."""
    return self.epoch_s[0] - float(np.median(self.timed_s))


def _n_params(tree: Any) -> int:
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


def run_brax_ppo(env: CorridorEnv, cfg: TrainConfig, timed_epochs: int,
                 updates_per_epoch: int) -> BraxRun:
  """Trains Brax's PPO on `env` for `WARMUP_EPOCHS + timed_epochs` epochs and times them."""
  from brax.training.agents.ppo import train as ppo
  brax_env = BraxCorridor(env)
  epochs = WARMUP_EPOCHS + timed_epochs
  steps_per_epoch = updates_per_epoch * cfg.steps_per_update
  epoch_s, stamps = [], []

  def progress(step: int, metrics: dict[str, Any]) -> None:
    stamps.append(time.perf_counter())
    epoch_s.append(steps_per_epoch / float(metrics["training/sps"]))

  t = time.perf_counter()
  with device_put_replicated_shim():
    _, params, _ = ppo.train(
        environment=brax_env, eval_env=_NoEvalEnv(brax_env), num_eval_envs=1,
        wrap_env=False, run_evals=False, max_devices_per_host=1,
        num_timesteps=epochs * steps_per_epoch, num_evals=epochs + 1, progress_fn=progress,
        **brax_kwargs(cfg))
  total_s = time.perf_counter() - t
  between = np.diff(stamps)[WARMUP_EPOCHS - 1:]
  return BraxRun(epoch_s=tuple(epoch_s), wall_between_s=tuple(float(x) for x in between),
                 env_steps_per_epoch=steps_per_epoch, total_s=total_s,
                 policy_params=_n_params(params[1]), value_params=_n_params(params[2]))
