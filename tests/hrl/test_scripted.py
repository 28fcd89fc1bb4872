"""The scripted HL (`hrljax.hrl.scripted`): hand-placed walls, and a point walker that follows
it through every layout of a pool."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax.envs import arena, make_config
from hrljax.envs import minimap as mm
from hrljax.envs.arena import Layout
from hrljax.hrl import scripted
from hrljax.hrl.acting import BlockClock
from hrljax.hrl.guiding import SUBGOAL_DIRECTIONS
from hrljax.hrl.trainer import Trainer, make_train

from tests.run.conftest import tiny_config

CFG = make_config("short")
"""Short arena: 6 m wide, cells of 0.25 m, a 16 m window (24 x 64)."""


def _one_wall(x: float, side: int, coverage: float) -> Layout:
  """A layout whose first wall stands at `x`, the others far past the goal's side of it."""
  a = CFG.arena
  n = a.n_walls
  wall_x = jnp.asarray([x] + [x + 40.0 + 5.0 * i for i in range(n - 1)], jnp.float32)
  return Layout(wall_x=wall_x, side=jnp.asarray([side] * n, jnp.float32),
                coverage=jnp.full((n,), coverage, jnp.float32))


def _window(layout: Layout, pos) -> jax.Array:
  return mm.minimap(mm.course_map(layout, CFG), jnp.asarray(pos, jnp.float32), CFG)


def _aim(layout: Layout, pos) -> tuple[np.ndarray, bool]:
  p = jnp.asarray(pos, jnp.float32)
  aim, ahead = scripted.aim_point(_window(layout, pos), p, CFG)
  return np.asarray(aim), bool(ahead)


def test_aim_point_is_in_the_middle_of_the_gap_before_then_past_the_wall():
  """A wall from the left (+y) at x = 4 m covering 70% of 6 m leaves the gap y in
  [-3, -1.2]: centre -2.1 m (to a cell). Outside the gap's band the aim lies AIM_BEFORE_M
  before the wall, in it AIM_PAST_M past; a wall from the right mirrors it."""
  layout = _one_wall(4.0, +1, 0.70)
  aim, ahead = _aim(layout, (0.0, 0.0))
  assert ahead
  np.testing.assert_allclose(aim, [4.0 - scripted.AIM_BEFORE_M, -2.1], atol=0.25)
  aim, _ = _aim(layout, (0.0, -2.0))
  np.testing.assert_allclose(aim, [4.0 + scripted.AIM_PAST_M, -0.1], atol=0.25)
  aim, _ = _aim(_one_wall(4.0, -1, 0.70), (1.0, 0.5))
  np.testing.assert_allclose(aim, [3.0 - scripted.AIM_BEFORE_M, 2.1 - 0.5], atol=0.25)
  _, ahead = _aim(layout, (5.0, -2.0))
  assert not ahead


@pytest.mark.parametrize("pos, want", [
    ((0.0, 0.0), 7),     # 3.5 m to the aim, 2.1 m right: south-east (31 degrees)
    ((0.0, -2.1), 0),    # in line with the gap: east
    ((3.5, 1.0), 6),     # at the wall's face, left of the gap: south
    ((3.5, -1.4), 6),    # past the tip by less than the margin: still south
    ((4.1, -2.0), 0),    # in the gap: east
    ((5.5, -2.0), 0),    # past the wall, nothing else ahead in the window: east
    ((-1.0, -2.9), 0),   # in the band, right of the gap's centre: east (8 degrees)
])
def test_subgoal_by_hand(pos, want):
  """The nearest of the 8 directions (0 = east, counter-clockwise) to the aim point."""
  layout = _one_wall(4.0, +1, 0.70)
  got = scripted.subgoal(_window(layout, pos), jnp.asarray(pos, jnp.float32), CFG)
  assert int(got) == want


def _blocked(p: np.ndarray, rects: np.ndarray, radius: float, a) -> np.ndarray:
  """(L,) whether a disc at `p` (L, 2) overlaps one of its layout's wall rects (L, n, 4)
  [x0, x1, y0, y1] or a side wall."""
  near_x = np.clip(p[:, :1], rects[..., 0], rects[..., 1])
  near_y = np.clip(p[:, 1:], rects[..., 2], rects[..., 3])
  into_wall = np.any(np.hypot(p[:, :1] - near_x, p[:, 1:] - near_y) < radius, axis=-1)
  return into_wall | (np.abs(p[:, 1]) > a.width / 2 - radius)


@pytest.mark.parametrize("arena_name", ["short", "full"])
@pytest.mark.parametrize("radius", [0.3, 0.55], ids=["ball", "wider"])
def test_a_point_walker_following_it_reaches_the_goal_in_every_layout(arena_name, radius):
  """A disc of the ball's size (0.3 m) or wider (0.55 m) that moves 0.25 m a step along the
  scripted subgoal, picked anew every 2 steps (a 0.5 s block at 1 m/s), sliding along a wall
  it would enter, reaches the goal in every layout of the held-out pool within twice the
  straight course's steps."""
  cfg = make_config(arena_name)
  a = cfg.arena
  pool = arena.make_layouts(a, "eval")
  step, every = 0.25, 2
  cmaps = jax.vmap(lambda l: mm.course_map(l, cfg))(pool)
  rects = np.asarray(jax.vmap(lambda l: arena.wall_rects(l, a))(pool))
  decide = jax.jit(jax.vmap(lambda cmap, p: scripted.subgoal(mm.minimap(cmap, p, cfg), p, cfg)))
  p = np.zeros((rects.shape[0], 2))
  for t in range(int(2 * a.goal_x / step)):
    if t % every == 0:
      g = np.asarray(decide(cmaps, jnp.asarray(p, jnp.float32)))
    move = step * SUBGOAL_DIRECTIONS[g] * (p[:, :1] < a.goal_x)
    moved = np.zeros(len(p), bool)
    for candidate in (p + move, p + move * [1, 0], p + move * [0, 1]):
      ok = ~moved & ~_blocked(candidate, rects, radius, a)
      p = np.where(ok[:, None], candidate, p)
      moved |= ok
  stuck = np.flatnonzero(p[:, 0] < a.goal_x)
  assert stuck.size == 0, f"layouts {stuck} stuck at {p[stuck]}"


def test_the_hrl_scripted_agent_never_trains_its_hl(monkeypatch):
  """Tracing `hrl-scripted`'s update never reaches the HL's PPO update (for `hrl` it does)."""
  def refuse(*_):
    raise AssertionError("the HL update was traced")

  monkeypatch.setattr(Trainer, "_update_hl", refuse)
  for agent, traced in (("hrl-scripted", False), ("hrl", True)):
    trainer = make_train(tiny_config(agent=agent))
    state = jax.eval_shape(lambda: trainer.restart(trainer.init(jax.random.PRNGKey(0))))
    if traced:
      with pytest.raises(AssertionError, match="the HL update was traced"):
        jax.eval_shape(trainer.update, state)
    else:
      jax.eval_shape(trainer.update, state)


@pytest.mark.slow
def test_the_hrl_scripted_agent_decides_by_the_rule():
  """The actor's decision (what the rollout vmaps) in 16 start states is the rule's subgoal of
  its own HL input, with log-probability and value 0, sampled or greedy (the value the rollout
  bootstraps from, `Actor.hl_value`, is 0 too); the rule is not constant over them;
  `Actor.act` (the path of `load_policy` and rendering) picks the same subgoal."""
  cfg = tiny_config(agent="hrl-scripted")
  trainer = make_train(cfg)
  actor, env = trainer.actor, trainer.rollout.env
  state = trainer.init(jax.random.PRNGKey(0))
  hl, ll = state.hl.params, state.ll.params
  obs = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 16)).obs
  keys = jax.random.split(jax.random.PRNGKey(2), 16)
  rule = np.asarray(jax.vmap(lambda o: scripted.subgoal(o.minimap, o.pos, cfg.env))(obs))
  assert len(set(rule.tolist())) > 1
  for greedy in (False, True):
    d = jax.jit(jax.vmap(lambda o, k: actor.decide(hl, o, k, greedy)))(obs, keys)
    np.testing.assert_array_equal(np.asarray(d.subgoal), rule)
    np.testing.assert_array_equal(np.asarray(d.logp), 0.0)
    np.testing.assert_array_equal(np.asarray(d.value), 0.0)
  np.testing.assert_array_equal(np.asarray(jax.vmap(lambda o: actor.hl_value(hl, o))(obs)), 0.0)
  obs0 = jax.tree.map(lambda x: x[0], obs)
  _, clock = jax.jit(actor.act)(hl, ll, obs0, BlockClock.start(), jax.random.PRNGKey(3))
  assert int(clock.subgoal) == rule[0]
