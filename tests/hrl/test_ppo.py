"""The PPO update of one level on a toy categorical policy: the entropy bonus's schedule, its
weight reaching the gradient, and the entropy floor holding a policy that would settle."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.hrl import ppo
from hrljax.hrl.agent import LevelParams, Nets
from hrljax.hrl.config import PPOConfig, TrainConfig


@pytest.mark.parametrize("update, expected", [(0, 0.05), (3, 0.05), (4, 0.05), (9, 0.0275),
                                              (14, 0.005), (20, 0.005)])
def test_entropy_cost_schedule_hand_values(update, expected):
  """Linear from 0.05 at the first trained update (4) to 0.005 at the last (14)."""
  cfg = PPOConfig(entropy_cost=0.05, entropy_cost_final=0.005)
  np.testing.assert_allclose(ppo.entropy_cost(cfg, jnp.int32(update), 4, 14), expected,
                             rtol=1e-6)


def test_entropy_cost_without_a_final_value_is_constant():
  cfg = PPOConfig(entropy_cost=0.02)
  for update in (0, 7, 1000):
    assert float(ppo.entropy_cost(cfg, jnp.int32(update), 3, 10)) == pytest.approx(0.02)


def test_negative_final_entropy_cost_is_refused():
  with pytest.raises(ValueError, match="hl.entropy_cost_final"):
    TrainConfig(hl=PPOConfig(entropy_cost_final=-0.1)).validate()


def _toy():
  """A level whose policy is 4 logits (no input) and whose value is one scalar."""
  nets = Nets(policy={"logits": jnp.array([0.5, 0.0, -0.5, 0.2])}, value={"v": jnp.zeros(())})
  level = ppo.LevelState(params=LevelParams(nets=nets, normalizer=None), opt_state=None)

  def evaluate(nets, normalizer, inp, action, key):
    logits = jax.nn.log_softmax(nets.policy["logits"])
    entropy = -jnp.sum(jnp.exp(logits) * logits) * jnp.ones(action.shape)
    return logits[action], entropy, nets.value["v"] * jnp.ones(action.shape)

  n = 16
  action = jnp.arange(n) % 4
  samples = ppo.Samples(inp=jnp.zeros((n,)), action=action,
                        logp=jax.nn.log_softmax(nets.policy["logits"])[action],
                        adv=jnp.linspace(-1.0, 1.0, n), target=jnp.ones(n), weight=jnp.ones(n))
  return level, samples, evaluate


def test_entropy_weight_reaches_the_update():
  """Passing cfg.entropy_cost as the weight is the default, bitwise; a larger weight moves the
  logits towards uniform (their spread shrinks more)."""
  cfg = PPOConfig(entropy_cost=0.01, num_minibatches=2, update_epochs=2)
  level, samples, evaluate = _toy()
  optimizer = ppo.make_optimizer(cfg)
  level = level.replace(opt_state=optimizer.init(level.params.nets))
  key = jax.random.PRNGKey(0)
  run = lambda w: ppo.update(level, samples, key, evaluate, optimizer, cfg, w)[0]
  default, same, more = run(None), run(jnp.float32(0.01)), run(jnp.float32(1.0))
  for a, b in zip(jax.tree.leaves(default.params.nets), jax.tree.leaves(same.params.nets)):
    np.testing.assert_array_equal(a, b)
  spread = lambda s: float(jnp.std(s.params.nets.policy["logits"]))
  assert spread(more) < spread(default) - 1e-4


def _settle(cfg: PPOConfig, updates: int = 40, n: int = 64) -> float:
  """The toy policy's entropy (nats) after `updates` PPO updates, each on `n` actions drawn from
  the policy as it then is, whose advantages always favour action 0 (+1 for it, -1 for the
  others): what the ant's HL meets in east."""
  level, _, evaluate = _toy()
  optimizer = ppo.make_optimizer(cfg)
  level = level.replace(opt_state=optimizer.init(level.params.nets))

  @jax.jit
  def step(lv, key):
    key_act, key_update = jax.random.split(key)
    logp = jax.nn.log_softmax(lv.params.nets.policy["logits"])
    action = jax.random.categorical(key_act, logp, shape=(n,))
    samples = ppo.Samples(inp=jnp.zeros((n,)), action=action, logp=logp[action],
                          adv=jnp.where(action == 0, 1.0, -1.0), target=jnp.zeros(n),
                          weight=jnp.ones(n))
    return ppo.update(lv, samples, key_update, evaluate, optimizer, cfg)[0]

  for key in jax.random.split(jax.random.PRNGKey(0), updates):
    level = step(level, key)
  logp = jax.nn.log_softmax(level.params.nets.policy["logits"])
  return float(-jnp.sum(jnp.exp(logp) * logp))


def test_the_entropy_floor_holds_a_policy_that_would_settle():
  """Without a floor the toy policy falls from 1.34 nats to near 0 in 40 updates; under a floor
  of 1.0 (the default weight, 10) it stays near 1.0, and a higher floor holds it higher."""
  cfg = PPOConfig(learning_rate=0.05, entropy_cost=0.01, num_minibatches=2, update_epochs=2)
  free = _settle(cfg)
  held = _settle(dataclasses.replace(cfg, entropy_floor=1.0))
  assert free < 0.1
  assert 0.85 < held < 1.0
  assert 1.2 < _settle(dataclasses.replace(cfg, entropy_floor=1.5)) < 1.5


def test_a_negative_entropy_floor_is_refused():
  with pytest.raises(ValueError, match="hl.entropy_floor"):
    TrainConfig(hl=PPOConfig(entropy_floor=-0.5)).validate()
  with pytest.raises(ValueError, match="ll.entropy_floor_cost"):
    TrainConfig(ll=PPOConfig(entropy_floor_cost=-1.0)).validate()
