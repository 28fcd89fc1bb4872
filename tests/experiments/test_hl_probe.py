"""experiments/hl_probe.py: walkers placed free of walls, labelled by the rule; the HL's network
learns to agree with the rule on fresh layouts."""

import jax
import numpy as np
import pytest

from experiments import hl_probe
from hrljax.envs import make_config
from hrljax.envs.arena import make_layouts, wall_rects
from hrljax.hrl import scripted
from hrljax.run.errors import cli


def test_placements_are_free_and_labelled_by_the_rule():
  cfg = make_config("short")
  s = hl_probe.place(cfg, "fresh", 300, jax.random.PRNGKey(0))
  pos = np.asarray(s.x.vec[:, :2])
  assert s.x.minimap.shape == (300, *cfg.minimap_shape) and s.label.shape == (300,)
  assert np.all((pos[:, 0] >= 0) & (pos[:, 0] <= cfg.arena.goal_x))
  assert np.all(np.abs(pos[:, 1]) <= cfg.arena.width / 2 - hl_probe.CLEARANCE_M)
  np.testing.assert_allclose(np.hypot(s.x.vec[:, 2], s.x.vec[:, 3]), 1.0, atol=1e-6)
  for i in (0, 7, 123):
    want = scripted.subgoal(s.x.minimap[i], s.x.vec[i, :2], cfg)
    assert int(s.label[i]) == int(want)
  assert len(set(np.asarray(s.label).tolist())) >= 4
  rects = np.asarray(jax.vmap(lambda l: wall_rects(l, cfg.arena))(
      make_layouts(cfg.arena, "fresh")))[np.asarray(s.layout)]            # (300, n_walls, 4)
  dx = np.maximum(np.maximum(rects[..., 0] - pos[:, :1], pos[:, :1] - rects[..., 1]), 0)
  dy = np.maximum(np.maximum(rects[..., 2] - pos[:, 1:], pos[:, 1:] - rects[..., 3]), 0)
  assert np.hypot(dx, dy).min() >= hl_probe.CLEARANCE_M


def test_the_network_learns_to_agree_with_the_rule_on_fresh_layouts():
  """400 Adam steps on 3000 placements: from chance to well above always-east on layouts the
  network never saw."""
  record = hl_probe.train_probe(make_config("short"), 3000, 400, 256, 0, every=400,
                                log=lambda *_: None)
  first, last = record["curve"][0], record["curve"][-1]
  assert first["step"] == 0 and last["step"] == 400
  assert first["fresh"] < 0.4
  assert last["fresh"] > record["always_east"] + 0.3
  assert 0.3 < record["always_east"] < 0.6 and sum(record["fresh_label_shares"]) == pytest.approx(1)


def test_bad_counts_are_one_line_errors(tmp_path, capsys):
  assert cli(hl_probe.main, ["--steps", "0", "--out", str(tmp_path / "p")]) == 2
  assert capsys.readouterr().err == "error: --steps must be at least 1, got 0\n"
  assert not (tmp_path / "p").exists()
