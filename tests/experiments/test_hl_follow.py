"""experiments.hl_follow: the ideal follower's walls by hand, an east-only HL against the walls'
geometry, the scripted rule through a whole pool, and the CLI on a tiny population run."""

from __future__ import annotations

import json
import math
import os

import imageio.v2 as imageio
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import hl_follow
from hrljax.envs import arena, make_config
from hrljax.run import loop
from hrljax.run.errors import cli
from tests.cli_errors import one_line_error
from tests.run.conftest import POPULATION_SEEDS, tiny_config

ENV = make_config("short")
"""Short arena: 3 walls, 6 m wide, the goal line at x = 18 m, 1000 steps of 0.05 s."""
R = 0.3


def test_blocked_by_hand():
  """A wall's face at x = 4 (rect [3.95, 4.05] x [-3, 1.2]): a disc of 0.3 m touches it from
  3.65 m on; past its tip (y = 1.2) it is free once 0.3 m above it; the side walls at |y| = 3."""
  rects = jnp.asarray([[3.95, 4.05, -3.0, 1.2]], jnp.float32)
  pos = jnp.asarray([[3.64, 0.0], [3.66, 0.0], [4.0, 1.49], [4.0, 1.51], [0.0, 2.69],
                     [0.0, -2.71]], jnp.float32)
  got = np.asarray(hl_follow.blocked(pos, rects, R, 3.0))
  np.testing.assert_array_equal(got, [False, True, True, False, False, True])


def _east(_, window, pos, heading):
  return jnp.zeros((), jnp.int32)


def test_an_east_only_hl_stops_at_the_first_wall_across_its_line():
  """From (0, 0) straight east at 2 m/s (0.1 m a step): the follower stops at the first wall
  whose rect comes within 0.3 m of y = 0, less than a step before touching it (it would cross
  the goal line in 180 steps where none does); every block asks for east."""
  pool = arena.make_layouts(ENV.arena, "eval")
  path = hl_follow.follow_pool(_east, None, pool, ENV, 10, 2.0, R)
  rects = np.asarray(jax.vmap(lambda l: arena.wall_rects(l, ENV.arena))(pool))
  for i in range(rects.shape[0]):
    stops = []
    for x0, _, y0, y1 in rects[i]:
      dy = float(np.clip(0.0, y0, y1))
      if abs(dy) < R:
        stops.append(x0 - math.sqrt(R * R - dy * dy))
    end_x = path.pos[i, -1, 0]
    if stops:
      assert min(stops) - 0.1 - 1e-4 < end_x <= min(stops) + 1e-4, (i, end_x, min(stops))
      assert path.done_at[i] == ENV.time_limit
    else:
      assert path.done_at[i] == 179 and end_x >= ENV.arena.goal_x
  s = hl_follow.summary(path, ENV.arena.goal_x)
  assert s["subgoal_share"][0] == 1.0
  solved = path.done_at < ENV.time_limit
  assert s["success"] == pytest.approx(solved.mean())
  blocks = path.new_block
  assert s["rule_agreement"] == pytest.approx((path.rule[blocks] == 0).mean())
  assert s["success"] == 0.0  # every wall covers 60-75% of the width: the middle line too


def test_the_scripted_rule_leads_the_follower_through_every_layout():
  """The rule picking every 0.5 m (k = 5 at 2 m/s) solves every held-out layout of the short
  arena, never takes the follower backwards past its start, and agrees with itself."""
  pool = arena.make_layouts(ENV.arena, "eval")
  path = hl_follow.follow_pool(hl_follow.rule_decide(ENV), None, pool, ENV, 5, 2.0, R)
  s = hl_follow.summary(path, ENV.arena.goal_x)
  assert s["success"] == 1.0 and s["layouts"] == ENV.arena.eval_pool_size
  assert s["rule_agreement"] == 1.0
  assert s["x_reached"] == pytest.approx(ENV.arena.goal_x)
  assert 180 <= s["median_steps_to_goal"] < 400
  assert path.pos[..., 0].min() > -0.5
  for i, ep in enumerate(hl_follow.episodes(path, pool, ENV, 2)):
    assert ep.success and ep.layout == i and ep.steps == path.done_at[i] + 1
    assert ep.path[-1, 0] >= ENV.arena.goal_x > ep.path[-2, 0]
    assert len(ep.subgoals) == math.ceil(ep.steps / 5) == len(ep.block_starts)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> str:
  """A finished two-update HRL population run of ball (`population_source`'s config)."""
  d = str(tmp_path_factory.mktemp("runs") / "hrl-ball-population")
  loop.train(tiny_config(seeds=POPULATION_SEEDS), d, log=lambda *_: None)
  return d


def test_cli_follows_every_members_hl_and_writes_json(run_dir, tmp_path, capsys):
  """Each member's HL and the rule, one line each; the JSON holds the same, per member seed;
  the member's figures are what `follow_pool` gives its HL directly."""
  out, png = str(tmp_path / "follow.json"), str(tmp_path / "follow.png")
  argv = [run_dir, "--all-members", "--out", out, "--png", png, "--draw", "2"]
  assert cli(hl_follow.main, argv) == 0
  lines = capsys.readouterr().out.splitlines()
  assert lines[0].startswith("scripted rule") and lines[-2:] == [f"wrote {png}", f"wrote {out}"]
  height, width = imageio.imread(png).shape[:2]
  assert width > height > 100  # three rows (the rule, two members) of two corridor panels
  assert [ln.split()[1] for ln in lines[1:3]] == ["0", "1"]
  got = json.load(open(out))
  assert [m["seed"] for m in got["members"]] == list(POPULATION_SEEDS)
  assert got["k"] == 5 and got["layouts"] == "eval" and got["rule"]["rule_agreement"] == 1.0
  from hrljax.policy import load_policy
  policy = load_policy(run_dir, member=1)
  cfg = policy.config
  pool = arena.make_layouts(cfg.env.arena, "eval")
  direct = hl_follow.summary(hl_follow.follow_pool(
      hl_follow.hl_decide(cfg, policy.action_size), policy.hl_params, pool, cfg.env, cfg.k,
      hl_follow.BALL_SPEED_MPS, R), cfg.env.arena.goal_x)
  assert {k: got["members"][1][k] for k in direct} == direct


def _error(argv, capsys) -> str:
  return one_line_error(hl_follow.main, argv, capsys)


def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, capsys):
  assert "is not a run directory" in _error([str(tmp_path)], capsys)
  assert "unknown layout pool 'test'" in _error([run_dir, "--layouts", "test"], capsys)
  assert "--speed and --radius must be > 0" in _error([run_dir, "--speed", "0"], capsys)
  assert "member 2 does not exist" in _error([run_dir, "--member", "2"], capsys)
  assert "--draw must be at least 1" in _error([run_dir, "--png", "x.png", "--draw", "0"], capsys)
  assert not os.path.exists(os.path.join(run_dir, "hl-follow.json"))
