"""Subgoal directions, the quasi-metrics of Eq. (2), the guiding reward of Eq. (1) and the LL's
egocentric subgoal features, against hand-computed values."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.hrl import guiding
from hrljax.hrl.config import N_SUBGOALS

R2 = np.sqrt(2.0)


def test_directions_are_the_eight_compass_points():
  expected = [(1, 0), (1 / R2, 1 / R2), (0, 1), (-1 / R2, 1 / R2), (-1, 0), (-1 / R2, -1 / R2),
              (0, -1), (1 / R2, -1 / R2)]
  np.testing.assert_allclose(guiding.SUBGOAL_DIRECTIONS, expected, atol=1e-12)
  for j in range(N_SUBGOALS):
    np.testing.assert_allclose(guiding.direction(jnp.int32(j)), expected[j], atol=1e-6)


@pytest.mark.parametrize("metric, goal, expected", [
    # delta = (3, 4) throughout.
    ("projection", (1.0, 0.0), -3.0),
    ("projection", (0.0, 2.0), -4.0),         # divided by |g|
    ("projection", (-1.0, -1.0), 7.0 / R2),
    ("cosine", (1.0, 0.0), -0.6),
    ("cosine", (0.0, 2.0), -0.8),
    ("euclidean", (1.0, 0.0), np.sqrt(20.0)),  # |(2, 4)|
    ("euclidean", (3.0, 4.0), 0.0),
])
def test_dist_hand_values(metric, goal, expected):
  d = guiding.dist(jnp.array([3.0, 4.0]), jnp.array(goal), metric)
  np.testing.assert_allclose(d, expected, rtol=1e-6, atol=1e-6)


def test_dist_at_zero_displacement():
  zero, g = jnp.zeros(2), jnp.array([1.0, 0.0])
  assert guiding.dist(zero, g, "projection") == 0.0
  assert guiding.dist(zero, g, "cosine") == 0.0  # defined as 0, not NaN
  np.testing.assert_allclose(guiding.dist(zero, g, "euclidean"), 1.0)


def test_dist_rejects_unknown_metric():
  with pytest.raises(ValueError, match="unknown guide metric"):
    guiding.dist(jnp.zeros(2), jnp.ones(2), "manhattan")


@pytest.mark.parametrize("metric, subgoal, expected", [
    # start (1, -2), next (4, 2): displacement (3, 4); k = 5.
    ("projection", 0, 3.0 / 5),
    ("projection", 1, 7.0 / R2 / 5),
    ("projection", 2, 4.0 / 5),
    ("projection", 4, -3.0 / 5),
    ("cosine", 0, 0.6 / 5),
    ("cosine", 2, 0.8 / 5),
    ("cosine", 6, -0.8 / 5),
    ("euclidean", 0, -np.sqrt(20.0) / 5),
    ("euclidean", 2, -np.sqrt(9.0 + 9.0) / 5),
])
def test_guiding_reward_hand_values(metric, subgoal, expected):
  fn = jax.jit(guiding.guiding_reward, static_argnums=(3, 4))
  r = fn(jnp.array([4.0, 2.0]), jnp.array([1.0, -2.0]), jnp.int32(subgoal), 5, metric)
  np.testing.assert_allclose(r, expected, rtol=1e-6)


# A hand-made block of k = 3 steps from o_t = (0, 0): after each action the walker is at
# (1, 0), (1, 1), (2, 1); subgoal 0 points along +x. Eq. (1) summed over the observations that
# follow the block's k actions, r^I_t = -(1/k) sum_{i=1..k} dist(o_{t+i} - o_t, g_t):
#   projection: -(1/3) (-1 - 1 - 2) = 4/3
#   cosine:     -(1/3) -(1 + 1/sqrt2 + 2/sqrt5)
#   euclidean:  -(1/3) (0 + 1 + sqrt2)
EQ1 = {"projection": 4.0 / 3, "cosine": (1 + 1 / R2 + 2 / np.sqrt(5)) / 3,
       "euclidean": -(1 + R2) / 3}


@pytest.mark.parametrize("metric", ["projection", "cosine", "euclidean"])
def test_block_of_dense_rewards_sums_to_eq1(metric):
  """The LL's dense rewards r^L_{t+i} = -(1/k) dist(o_{t+i+1} - o_t, g) add up to Eq. (1).

  Eq. (1) is read with o_{t+i} the observation after the block's i-th action (i = 1..k), so each
  dense reward rewards the action it follows; the literal i = 0 term, dist(0, g), would reward
  no action.
  """
  k, start = 3, jnp.array([0.0, 0.0])
  after = jnp.array([[1.0, 0.0], [1.0, 1.0], [2.0, 1.0]])
  r = jax.vmap(guiding.guiding_reward, in_axes=(0, None, None, None, None))(
      after, start, jnp.int32(0), k, metric)
  np.testing.assert_allclose(jnp.sum(r), EQ1[metric], rtol=1e-6)
  if metric == "projection":
    np.testing.assert_allclose(r, [1 / 3, 1 / 3, 2 / 3], rtol=1e-6)


def test_block_sum_matches_eq1_on_a_random_trajectory():
  rng = np.random.default_rng(1)
  k = 7
  pos = np.cumsum(rng.normal(size=(k + 1, 2)), axis=0).astype(np.float32)
  for metric in ("projection", "cosine", "euclidean"):
    for j in range(N_SUBGOALS):
      g = guiding.SUBGOAL_DIRECTIONS[j]
      dense = [float(guiding.guiding_reward(jnp.asarray(pos[i + 1]), jnp.asarray(pos[0]),
                                            jnp.int32(j), k, metric)) for i in range(k)]
      delta = pos[1:] - pos[0]
      d = {"projection": -delta @ g,
           "cosine": -(delta @ g) / np.linalg.norm(delta, axis=1),
           "euclidean": np.linalg.norm(delta - g, axis=1)}[metric]
      np.testing.assert_allclose(sum(dense), -d.sum() / k, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("metric, subgoal, expected", [
    # start (1, -2), before the step (2, -1), after it (4, 2): from (1, 1) to (3, 4) since the
    # block's start.
    ("projection", 0, 3.0 - 1.0),
    ("projection", 2, 4.0 - 1.0),
    ("projection", 5, (-7.0 + 2.0) / R2),
    ("cosine", 0, 0.6 - 1 / R2),
    ("euclidean", 0, 1.0 - np.sqrt(20.0)),
])
def test_progress_reward_hand_values(metric, subgoal, expected):
  fn = jax.jit(guiding.progress_reward, static_argnums=(4,))
  r = fn(jnp.array([2.0, -1.0]), jnp.array([4.0, 2.0]), jnp.array([1.0, -2.0]),
         jnp.int32(subgoal), metric)
  np.testing.assert_allclose(r, expected, rtol=1e-5)


@pytest.mark.parametrize("metric", ["projection", "cosine", "euclidean"])
def test_progress_rewards_of_a_block_telescope(metric):
  """A block's 'progress' rewards add up to dist(0, g) - dist(o_{t+k} - o_t, g), whatever the
  path: for 'projection', the displacement along g; unlike the 'average' form, a step that
  does not move earns nothing."""
  rng = np.random.default_rng(2)
  k = 6
  pos = np.cumsum(rng.normal(size=(k + 1, 2)), axis=0).astype(np.float32)
  pos[3] = pos[2]  # the third step stands still
  for j in range(N_SUBGOALS):
    r = [float(guiding.step_reward("progress", jnp.asarray(pos[i]), jnp.asarray(pos[i + 1]),
                                   jnp.asarray(pos[0]), jnp.int32(j), k, metric))
         for i in range(k)]
    g = jnp.asarray(guiding.SUBGOAL_DIRECTIONS[j], jnp.float32)
    total = float(guiding.dist(jnp.zeros(2), g, metric)
                  - guiding.dist(jnp.asarray(pos[k] - pos[0]), g, metric))
    np.testing.assert_allclose(sum(r), total, rtol=1e-5, atol=1e-5)
    assert r[2] == 0.0
    if metric == "projection":
      np.testing.assert_allclose(sum(r), (pos[k] - pos[0]) @ guiding.SUBGOAL_DIRECTIONS[j],
                                 rtol=1e-5, atol=1e-5)


def test_step_reward_average_form_is_eq1_and_bad_forms_are_refused():
  args = jnp.array([2.0, -1.0]), jnp.array([4.0, 2.0]), jnp.array([1.0, -2.0]), jnp.int32(0)
  np.testing.assert_allclose(guiding.step_reward("average", *args, 5, "projection"), 3.0 / 5,
                             rtol=1e-6)
  with pytest.raises(ValueError, match="unknown guide form 'sum'; valid: average, progress"):
    guiding.step_reward("sum", *args, 5, "projection")


def test_subgoal_features_hand_values():
  f = guiding.subgoal_features(jnp.int32(2), jnp.float32(np.pi / 2))
  assert f.shape == (guiding.SUBGOAL_FEATURES,)
  np.testing.assert_allclose(f[:N_SUBGOALS], np.eye(N_SUBGOALS)[2])
  np.testing.assert_allclose(f[N_SUBGOALS:], [1.0, 0.0], atol=1e-6)  # +y while facing +y: ahead
  f = guiding.subgoal_features(jnp.int32(0), jnp.float32(np.pi / 2))
  np.testing.assert_allclose(f[N_SUBGOALS:], [0.0, -1.0], atol=1e-6)  # +x while facing +y: right
  f = guiding.subgoal_features(jnp.int32(5), jnp.float32(0.0))
  np.testing.assert_allclose(f[N_SUBGOALS:], [-1 / R2, -1 / R2], atol=1e-6)  # behind, right


def test_subgoal_features_are_egocentric():
  """The last two features are the subgoal direction in the walker's frame, R(-heading) g."""
  headings = jnp.array([-3.0, -1.2, 0.0, 0.4, 2.5])
  for j in range(N_SUBGOALS):
    f = jax.vmap(guiding.subgoal_features, in_axes=(None, 0))(jnp.int32(j), headings)
    g = guiding.SUBGOAL_DIRECTIONS[j]
    c, s = np.cos(np.asarray(headings)), np.sin(np.asarray(headings))
    body = np.stack([c * g[0] + s * g[1], -s * g[0] + c * g[1]], axis=-1)
    np.testing.assert_allclose(f[:, N_SUBGOALS:], body, atol=1e-6)
  # Turning walker and subgoal by 90 degrees together leaves the egocentric part unchanged.
  a = guiding.subgoal_features(jnp.int32(1), jnp.float32(0.3))
  b = guiding.subgoal_features(jnp.int32(3), jnp.float32(0.3 + np.pi / 2))
  np.testing.assert_allclose(a[N_SUBGOALS:], b[N_SUBGOALS:], atol=1e-6)
