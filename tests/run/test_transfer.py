"""`make transfer`: the frozen HL stays the source's, the LL learns from guiding rewards only,
HLs move between bodies of other sizes, and bad requests end in one-line errors."""

import dataclasses
import json
import os
import re
import tarfile

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrljax import transfer
from hrljax.hrl import guiding, targets
from hrljax.hrl.trainer import make_train
from hrljax.policy import load_policy
from hrljax.run import configio, rundir, source
from hrljax.run.errors import cli

from tests.cli_errors import one_line_error
from tests.run.conftest import POPULATION_SEEDS, tiny_config


def _same(a, b) -> bool:
  la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
  return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y))
                                    for x, y in zip(la, lb))


def _error(argv, capsys) -> str:
  return one_line_error(transfer.main, argv, capsys)


def _fake_run(root, name, cfg) -> str:
  run_dir = os.path.join(root, name)
  os.makedirs(os.path.join(run_dir, rundir.CHECKPOINT_DIR, "1"))
  configio.save(cfg, os.path.join(run_dir, rundir.CONFIG_FILE))
  return run_dir


def test_frozen_transfer_keeps_each_members_source_hl_bitwise(population_source, tmp_path):
  """From a population source, member i keeps source member i's HL bitwise (the seeds default
  to the source's) while its LL, finetuned from source member i's, learns."""
  run_dir = str(tmp_path / "to-damaged")
  argv = ["--src", "ball", "--dst", "damaged-ball", "--ckpt", population_source, "--ll",
          "finetune", "--run", run_dir]
  assert cli(transfer.main, argv) == 0
  for i in range(2):
    src, dst = load_policy(population_source, member=i), load_policy(run_dir, member=i)
    assert dst.config.body == "damaged-ball" and dst.config.freeze_hl
    assert dst.update == 2 and dst.seed == POPULATION_SEEDS[i]
    assert _same(dst.hl_params, src.hl_params)
    assert not _same(dst.ll_params.nets, src.ll_params.nets)
  other = load_policy(population_source, member=1)
  assert not _same(load_policy(run_dir, member=0).hl_params.nets, other.hl_params.nets)
  info = json.load(open(os.path.join(run_dir, source.SOURCE_FILE)))
  assert info["source_run"] == population_source and info["hl"] == "frozen"
  assert info["ll"] == "finetune" and info["source_members"] == [0, 1]


def test_load_policy_builds_no_trainer(population_source, monkeypatch):
  """`load_policy` restores from the actor and the held-out env alone (no trainer, no training
  env), and each member's parameters are the checkpoint's leaves."""
  from hrljax.envs import corridor
  from hrljax.hrl import trainer
  from hrljax.run import checkpoint
  built = []
  real = corridor.CorridorEnv.__init__
  monkeypatch.setattr(corridor.CorridorEnv, "__init__",
                      lambda self, cfg, walker, layouts="train": built.append(layouts) or
                      real(self, cfg, walker, layouts))
  monkeypatch.setattr(trainer, "make_train", lambda cfg: pytest.fail("a trainer was built"))
  policy = load_policy(population_source, member=1)
  assert built == ["eval"]
  saved = checkpoint.leaves(os.path.join(population_source, rundir.CHECKPOINT_DIR))
  ll = {k: v for k, v in saved.items() if k.startswith("['ll']['params']")}
  assert len(ll) == len(jax.tree.leaves(policy.ll_params)) > 0
  for path, x in jax.tree_util.tree_flatten_with_path(policy.ll_params)[0]:
    key = "['ll']['params']" + re.sub(r"\.(\w+)", r"['\1']", jax.tree_util.keystr(path))
    np.testing.assert_array_equal(np.asarray(x), ll[key][1])


def test_every_member_from_one_source_member(population_source, tmp_path):
  """`--src-member 1` starts every member (other seeds) from source member 1's HL."""
  run_dir = str(tmp_path / "from-member-1")
  argv = ["--src", "ball", "--dst", "damaged-ball", "--ckpt", population_source, "--ll",
          "finetune", "--src-member", "1", "--seeds", "5", "6", "--run", run_dir]
  assert cli(transfer.main, argv) == 0
  src = load_policy(population_source, member=1)
  for i in range(2):
    dst = load_policy(run_dir, member=i)
    assert dst.seed == (5, 6)[i] and _same(dst.hl_params, src.hl_params)
  assert json.load(open(os.path.join(run_dir, source.SOURCE_FILE)))["source_members"] == [1, 1]


def test_population_sizes_must_match(population_source, tmp_path, capsys):
  err = _error(["--src", "ball", "--dst", "damaged-ball", "--ckpt", population_source,
                "--seeds", "1", "2", "3", "--run", str(tmp_path / "x")], capsys)
  assert "2 member(s) and the transfer 3" in err and "--src-member" in err
  err = _error(["--src", "ball", "--dst", "damaged-ball", "--ckpt", population_source,
                "--src-member", "2", "--run", str(tmp_path / "y")], capsys)
  assert "members 0-1" in err
  assert not os.path.exists(tmp_path / "x") and not os.path.exists(tmp_path / "y")


def test_ll_reward_stream_is_the_guiding_reward_alone(source_run):
  """Recomputes Eq. (1)'s dense terms from the rollout's positions: the LL's training rewards
  equal them exactly, so no task-reward term reaches the LL."""
  cfg = dataclasses.replace(load_policy(source_run).config, body="damaged-ball", freeze_hl=True,
                            guide_form="average")
  trainer = make_train(cfg)
  hl = load_policy(source_run).hl_params
  state = jax.jit(lambda k: trainer.init(k, hl))(jax.random.PRNGKey(1))
  _, blocks = jax.jit(lambda s: trainer.rollout.run(s.hl.params, s.ll.params, s.carry, 2))(state)
  stream = np.asarray(targets.ll_rewards(blocks, cfg.agent_spec.ll_reward))
  s = jax.device_get(blocks.ll)
  start = np.asarray(blocks.decision.start_pos)[:, None]
  g = guiding.SUBGOAL_DIRECTIONS[np.asarray(blocks.decision.subgoal)][:, None]
  expected = np.sum((s.pos - start) * g, axis=-1) / cfg.k * s.valid
  np.testing.assert_allclose(stream, expected, atol=1e-5)
  assert np.abs(s.task_reward).max() > 0.1 and not np.allclose(stream, s.task_reward)


@pytest.mark.parametrize("body", ["ant", "ant-1leg"])
def test_hl_drives_bodies_of_other_sizes(source_run, body):
  """The ball's HL takes the first decisions of an Ant (8 actions) and a one-legged Ant (2)."""
  src = load_policy(source_run)
  trainer = make_train(dataclasses.replace(src.config, body=body, freeze_hl=True))
  assert trainer.env.action_size == {"ant": 8, "ant-1leg": 2}[body]
  state = jax.jit(lambda k: trainer.init(k, src.hl_params))(jax.random.PRNGKey(2))
  assert _same(state.hl.params, src.hl_params)
  d = state.carry.decision
  logits = trainer.actor.high.logits(src.hl_params, d.hl_in)
  expected = jnp.take_along_axis(jax.nn.log_softmax(logits), d.subgoal[:, None], 1)[:, 0]
  np.testing.assert_allclose(np.asarray(d.logp), np.asarray(expected), atol=1e-5)


def test_unknown_body_or_agent(capsys):
  assert "valid bodies" in _error(["--src", "ball", "--dst", "octopus"], capsys)
  assert "valid agents" in _error(["--src", "ball", "--dst", "ant", "--agent", "ppo"], capsys)
  assert "HL mode" in _error(["--src", "ball", "--dst", "ant", "--hl", "thaw"], capsys)


def test_missing_or_unreadable_source(tmp_path, monkeypatch, capsys):
  monkeypatch.chdir(tmp_path)
  assert "make train BODY=ant" in _error(["--src", "ant", "--dst", "ant-1leg"], capsys)
  assert "not a run directory" in _error(["--src", "ball", "--dst", "ant", "--ckpt",
                                          str(tmp_path / "nowhere")], capsys)
  bad = tmp_path / "broken"
  bad.mkdir()
  (bad / rundir.CONFIG_FILE).write_text("{not json")
  assert "cannot read" in _error(["--src", "ball", "--dst", "ant", "--ckpt", str(bad)], capsys)


def test_flat_run_is_not_an_hrl_source(tmp_path, capsys):
  flat = _fake_run(str(tmp_path), "flat-ball", tiny_config(agent="flat"))
  assert "flat run" in _error(["--src", "ball", "--dst", "ant", "--ckpt", flat], capsys)


def test_incompatible_arenas_are_named(source_run, capsys):
  err = _error(["--src", "ball", "--dst", "ant", "--ckpt", source_run,
                "--env.arena.width", "4.0", "--env.control-dt", "0.1"], capsys)
  assert "env.arena.width" in err and "env.control_dt" in err


def test_finetuning_an_ll_of_another_size_is_refused(source_run, capsys):
  err = _error(["--src", "ball", "--dst", "ant", "--ckpt", source_run, "--ll", "finetune"],
               capsys)
  assert "LL=fresh" in err


SOFT_LL = {"ll_discount_mode": "block", "ll_boundary_discount": 0.5, "guide_form": "progress",
           "ll_fall_reward": 0.0}
"""The soft ball source's LL settings (block discount, halved across a boundary, progress)."""


def _planned_ll(tmp_path, body: str, dst: str, *flags: str) -> tuple:
  src = _fake_run(str(tmp_path), f"src-{body}-{dst}-{len(flags)}",
                  tiny_config(body=body, **SOFT_LL))
  cfg = transfer.plan(["--src", body, "--dst", dst, "--ckpt", src, "--run",
                       str(tmp_path / f"to-{dst}-{len(flags)}"), *flags])[2]
  return cfg.ll_discount_mode, cfg.ll_boundary_discount, cfg.guide_form, cfg.ll_fall_reward


def test_a_fresh_ll_on_a_body_that_can_fall_first_takes_the_falling_ll(tmp_path):
  """Ball -> ant: the fresh ant LL's discount, guide and fall reward are `FALLING_LL`'s; a flag
  given keeps its value; ball -> damaged ball (cannot fall) and ant -> ant-2legs (the source
  could fall too) keep the source's."""
  assert _planned_ll(tmp_path, "ball", "ant") == ("constant", 0.0, "average", -1.0)
  assert _planned_ll(tmp_path, "ball", "ant-1leg", "--ll-fall-reward", "-2",
                     "--guide-form=progress") == ("constant", 0.0, "progress", -2.0)
  assert _planned_ll(tmp_path, "ball", "ant", "--ll-discount-mode", "block",
                     "--ll-boundary-discount", "0.5") == ("block", 0.5, "average", -1.0)
  soft = ("block", 0.5, "progress", 0.0)
  assert _planned_ll(tmp_path, "ball", "damaged-ball") == soft
  assert _planned_ll(tmp_path, "ant", "ant-2legs") == soft


def test_the_transfer_notes_what_it_changed_and_how_to_keep_the_sources():
  """Ball -> ant: one note naming the changed settings and the flags that keep the source's
  (only those that differ and were not given); none when every one was given or none differs.
  An Ant source's block discount inherited by a damaged Ant: the leap-and-flip note, unless
  `--ll-discount-mode` is given (either spelling)."""
  ball = tiny_config(**SOFT_LL)
  ant = dataclasses.replace(ball, body="ant", ll_discount_mode="constant",
                            ll_boundary_discount=0.0, guide_form="average", ll_fall_reward=-1.0)
  (note,) = transfer.notes(ball, ant, "fresh", [])
  assert note.startswith("note: the ant can fall and the ball could not: its fresh LL takes "
                         "--ll-discount-mode constant --ll-boundary-discount 0 --guide-form "
                         "average --ll-fall-reward -1 (")
  assert note.endswith("give --ll-discount-mode block --ll-boundary-discount 0.5 --guide-form "
                       "progress --ll-fall-reward 0 to keep the source's")
  constant = tiny_config(ll_discount_mode="constant", ll_boundary_discount=0.0,
                         guide_form="average")  # a ball source of the constant settings
  (note,) = transfer.notes(constant, ant, "fresh", ["--guide-form", "average"])
  assert "takes --ll-fall-reward -1 (" in note and note.endswith("give --ll-fall-reward 0 to "
                                                                  "keep the source's")
  given = ["--ll-discount-mode", "constant", "--ll-boundary-discount=0", "--guide-form",
           "average", "--ll-fall-reward", "-1"]
  assert transfer.notes(ball, ant, "fresh", given) == []
  assert transfer.notes(dataclasses.replace(ball, **{f: getattr(ant, f) for f in SOFT_LL}), ant,
                        "fresh", []) == []
  block_ant = tiny_config(body="ant", **SOFT_LL)
  damaged = dataclasses.replace(block_ant, body="ant-2legs")
  (note,) = transfer.notes(block_ant, damaged, "fresh", ["--src", "ant", "--dst", "ant-2legs"])
  assert note.startswith("note: the ant-2legs LL takes the source's block discount")
  assert "--ll-discount-mode constant --ll-boundary-discount 0" in note
  assert transfer.notes(block_ant, damaged, "fresh", ["--ll-discount-mode", "block"]) == []
  assert transfer.notes(block_ant, damaged, "fresh", ["--ll-discount-mode=block"]) == []
  damaged_ball = dataclasses.replace(ball, body="damaged-ball")
  assert transfer.notes(ball, damaged_ball, "fresh", []) == []


def _archive(path, run_dir: str, arcname: str) -> str:
  with tarfile.open(path, "w:gz") as tar:
    tar.add(run_dir, arcname=arcname)
  return str(path)


def test_a_source_archive_is_unpacked_once_and_read_like_its_run(source_run, tmp_path,
                                                                monkeypatch, capsys):
  """`--ckpt X.tgz`: the one run inside goes to runs/unpacked/X/ (its checkpoint reads back as
  the source's) and is read from there the next time; another run under that name, an archive
  of two runs and a file that is no archive are one-line errors."""
  monkeypatch.chdir(tmp_path)
  tgz = _archive(tmp_path / "page-source.tgz", source_run, "study/source")
  argv = ["--src", "ball", "--dst", "damaged-ball", "--ckpt", tgz]
  src_dir = transfer.plan([*argv, "--run", "runs/a"])[0]
  assert src_dir == os.path.join("runs", rundir.UNPACKED_DIR, "page-source", "study", "source")
  assert "unpacked" in capsys.readouterr().out
  assert rundir.load_config(src_dir) == rundir.load_config(source_run)
  _, got, _ = rundir.load_population(src_dir)
  _, want, _ = rundir.load_population(source_run)
  assert _same(got.hl.params, want.hl.params) and _same(got.ll.params, want.ll.params)
  assert transfer.plan([*argv, "--run", "runs/b"])[0] == src_dir
  assert capsys.readouterr().out == ""
  assert sorted(os.listdir(os.path.join("runs", rundir.UNPACKED_DIR))) == ["page-source"]
  other = _fake_run(str(tmp_path / "other"), "source", tiny_config(k=4))
  moved = _archive(tmp_path / "elsewhere.tgz", other, "study/source")
  os.makedirs("second")
  os.replace(moved, "second/page-source.tgz")
  err = _error(["--src", "ball", "--dst", "damaged-ball", "--ckpt", "second/page-source.tgz"],
               capsys)
  assert "holds another run than second/page-source.tgz" in err
  two = tmp_path / "two.tgz"
  with tarfile.open(two, "w:gz") as tar:
    tar.add(source_run, arcname="a")
    tar.add(other, arcname="b")
  assert "holds 2 runs" in _error(["--src", "ball", "--dst", "ant", "--ckpt", str(two)], capsys)
  (tmp_path / "junk.tgz").write_bytes(b"not a tar")
  assert "cannot read the run archive" in _error(
      ["--src", "ball", "--dst", "ant", "--ckpt", str(tmp_path / "junk.tgz")], capsys)
  assert not [n for n in os.listdir(os.path.join("runs", rundir.UNPACKED_DIR))
              if n.startswith(".")]
