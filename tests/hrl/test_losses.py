"""GAE and the clipped PPO loss against hand-computed values and a plain-python loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.hrl import losses

JIT = pytest.mark.parametrize("jit", [False, True], ids=["eager", "jit"])


def _gae_loop(r, v, v_tp1, discount, cont, lam):
  """GAE by a backward python loop over floats."""
  adv, acc = [0.0] * len(r), 0.0
  for t in reversed(range(len(r))):
    delta = r[t] + discount[t] * v_tp1[t] - v[t]
    acc = delta + discount[t] * lam * cont[t] * acc
    adv[t] = acc
  return np.array(adv), np.array(adv) + np.array(v)


@JIT
def test_gae_hand_values(jit):
  # Step 2 is truncated (bootstraps from 9.0, stops the trace); step 3 terminates (no bootstrap).
  r = [1.0, 2.0, 3.0, 4.0]
  v = [0.5, 1.0, 1.5, 2.0]
  v_tp1 = [1.0, 1.5, 9.0, 3.0]
  discount = [0.9, 0.9, 0.9, 0.0]
  cont = [1.0, 1.0, 0.0, 0.0]
  # delta = [1 + .9 - .5, 2 + 1.35 - 1, 3 + 8.1 - 1.5, 4 - 2] = [1.4, 2.35, 9.6, 2.0]
  # A3 = 2.0; A2 = 9.6 (continue 0); A1 = 2.35 + .45 * 9.6 = 6.67; A0 = 1.4 + .45 * 6.67 = 4.4015
  fn = jax.jit(losses.gae, static_argnums=5) if jit else losses.gae
  adv, target = fn(*(jnp.array(x) for x in (r, v, v_tp1, discount, cont)), 0.5)
  np.testing.assert_allclose(adv, [4.4015, 6.67, 9.6, 2.0], rtol=1e-6)
  np.testing.assert_allclose(target, [4.9015, 7.67, 11.1, 4.0], rtol=1e-6)


def test_gae_lambda_one_is_discounted_return():
  """With lambda = 1 and no episode end the target is the n-step return with bootstrap."""
  r = jnp.array([1.0, -2.0, 0.5])
  v = jnp.array([3.0, 1.0, -4.0])
  v_tp1 = jnp.array([1.0, -4.0, 10.0])
  g = 0.9
  _, target = losses.gae(r, v, v_tp1, jnp.full(3, g), jnp.ones(3), 1.0)
  np.testing.assert_allclose(target, [1 - 2 * g + .5 * g**2 + 10 * g**3, -2 + .5 * g + 10 * g**2,
                                      .5 + 10 * g], rtol=1e-6)
  adv0, _ = losses.gae(r, v, v_tp1, jnp.full(3, g), jnp.ones(3), 0.0)
  np.testing.assert_allclose(adv0, r + g * v_tp1 - v, rtol=1e-6)  # lambda = 0: one-step TD


@JIT
def test_gae_matches_python_loop(jit):
  rng = np.random.default_rng(0)
  t = 23
  r, v, v_tp1 = (rng.normal(size=t).astype(np.float32) for _ in range(3))
  ends = rng.random(t) < 0.2
  term = ends & (rng.random(t) < 0.5)
  discount = np.where(term, 0.0, 0.97).astype(np.float32)
  cont = (~ends).astype(np.float32)
  fn = jax.jit(losses.gae, static_argnums=5) if jit else losses.gae
  adv, target = fn(*(jnp.asarray(x) for x in (r, v, v_tp1, discount, cont)), 0.8)
  ref_adv, ref_target = _gae_loop(r, v, v_tp1, discount, cont, 0.8)
  np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(target, ref_target, rtol=1e-5, atol=1e-5)


def _ppo_args(**kw):
  # Ratios exp(logp - logp_old) = [1, 1.5, 0.5, 3]; the last sample is padding (weight 0).
  args = dict(logp=jnp.log(jnp.array([1.0, 1.5, 0.5, 3.0])), logp_old=jnp.zeros(4),
              adv=jnp.array([1.0, 2.0, -1.0, 100.0]), value=jnp.array([1.0, 2.0, 3.0, 4.0]),
              target=jnp.array([1.5, 2.0, 1.0, 0.0]), entropy=jnp.array([1.0, 2.0, 3.0, 10.0]),
              weight=jnp.array([1.0, 1.0, 1.0, 0.0]), clip_eps=0.2, value_cost=0.5,
              entropy_cost=0.01, normalize_advantage=False)
  args.update(kw)
  return args


@JIT
def test_ppo_loss_hand_values(jit):
  fn = (jax.jit(losses.ppo_loss, static_argnames=("clip_eps", "value_cost", "entropy_cost",
                                                  "normalize_advantage")) if jit
        else losses.ppo_loss)
  terms = fn(**_ppo_args())
  # surrogate = min(ratio * A, clip(ratio, .8, 1.2) * A) = [1, min(3, 2.4), min(-.5, -.8)]
  np.testing.assert_allclose(terms.policy, -(1.0 + 2.4 - 0.8) / 3, rtol=1e-6)
  np.testing.assert_allclose(terms.value, 0.5 * (0.25 + 0.0 + 4.0) / 3, rtol=1e-6)
  np.testing.assert_allclose(terms.entropy, 2.0, rtol=1e-6)
  kl = (0.5 - np.log(1.5)) + (-0.5 - np.log(0.5))
  np.testing.assert_allclose(terms.approx_kl, kl / 3, rtol=1e-5)
  np.testing.assert_allclose(terms.clip_fraction, 2 / 3, rtol=1e-6)
  np.testing.assert_allclose(terms.total, -2.6 / 3 + 0.5 * 4.25 / 6 - 0.01 * 2.0, rtol=1e-6)


def test_entropy_floor_adds_the_squared_shortfall_only():
  """The real samples' mean entropy is 2.0: a floor of 2.5 at weight 0.3 adds 0.3 x 0.5^2 to the
  loss, and the gradient on each real sample's entropy grows from the bonus's -0.01 / 3 to
  -(0.01 + 0.3 x 2 x 0.5) / 3; a floor of 1.5 adds nothing."""
  base = losses.ppo_loss(**_ppo_args())
  below = losses.ppo_loss(**_ppo_args(entropy_floor=2.5, entropy_floor_cost=0.3))
  above = losses.ppo_loss(**_ppo_args(entropy_floor=1.5, entropy_floor_cost=0.3))
  np.testing.assert_allclose(below.total, base.total + 0.075, rtol=1e-6)
  np.testing.assert_allclose(above.total, base.total, rtol=1e-7)
  grad = jax.grad(lambda e: losses.ppo_loss(**_ppo_args(
      entropy=e, entropy_floor=2.5, entropy_floor_cost=0.3)).total)(_ppo_args()["entropy"])
  np.testing.assert_allclose(grad, [-(0.01 + 0.3 * 2 * 0.5) / 3] * 3 + [0.0], rtol=1e-5)


def test_ppo_loss_normalises_advantages_over_real_samples_only():
  # Real advantages [1, 2, 3]: mean 2, std sqrt(2/3), so normalised [-1.2247, 0, 1.2247]; the
  # padding's 100 must not enter the statistics. Ratio 1.5 on the third sample clips to 1.2.
  terms = losses.ppo_loss(**_ppo_args(logp=jnp.log(jnp.array([1.0, 1.0, 1.5, 1.0])),
                                      adv=jnp.array([1.0, 2.0, 3.0, 100.0]),
                                      normalize_advantage=True))
  a = 1.0 / np.sqrt(2.0 / 3.0)
  np.testing.assert_allclose(terms.policy, -(-a + 0.0 + 1.2 * a) / 3, rtol=1e-5)


def test_ppo_loss_ignores_padding():
  """Padding changes no term, and gets no gradient."""
  base = losses.ppo_loss(**_ppo_args())
  other = losses.ppo_loss(**_ppo_args(logp=jnp.log(jnp.array([1.0, 1.5, 0.5, 40.0])),
                                      adv=jnp.array([1.0, 2.0, -1.0, -7.0]),
                                      value=jnp.array([1.0, 2.0, 3.0, -50.0]),
                                      entropy=jnp.array([1.0, 2.0, 3.0, -3.0])))
  for a, b in zip(jax.tree.leaves(base), jax.tree.leaves(other)):
    np.testing.assert_allclose(a, b, rtol=1e-6)
  grads = jax.grad(lambda lp, val: losses.ppo_loss(**_ppo_args(logp=lp, value=val)).total,
                   argnums=(0, 1))(_ppo_args()["logp"], _ppo_args()["value"])
  # Only the unclipped sample 0 moves the policy: d(-ratio * A / 3) / dlogp = -1/3; samples 1 and
  # 2 sit on the clipped branch of the min.
  np.testing.assert_allclose(grads[0], [-1 / 3, 0.0, 0.0, 0.0], atol=1e-7)
  np.testing.assert_allclose(grads[1], [0.5 * -0.5 / 3, 0.0, 0.5 * 2.0 / 3, 0.0], atol=1e-7)
