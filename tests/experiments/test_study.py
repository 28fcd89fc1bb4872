"""experiments.study: the paper's studies resolve through the real parsers, the scheduler's
order and budgets (with a fake launcher and clock), the process path (with a fake entry
point), the report on hand-written runs, and one tiny study trained, stopped, resumed,
skipped, reported and packed in this process."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import sys
import tarfile
import textwrap
import time

import jax
import numpy as np
import pytest

from experiments import studies, study, summarize
from experiments.study import (COMPLETE, FAILED, INCOMPLETE, NO_TIME, SKIPPED, WAITING, Arm,
                               Budget, Comparison, Options, Study)
from hrljax import train, transfer
from hrljax.envs import ARENAS
from hrljax.hrl.config import TrainConfig
from hrljax.run import checkpoint, configio, metrics, rundir
from hrljax.run.errors import UserError, cli
from tests.run.conftest import TINY_FLAGS as RUN_TINY_FLAGS, tiny_config

SEEDS = (0, 1, 2, 3, 4)
TINY_FLAGS = tuple(a for name, value in RUN_TINY_FLAGS.items()
                   if name not in ("arena", "total-steps") for a in (f"--{name}", value))
"""`tests.run.conftest.tiny_config` as flags over the CPU machine defaults, but for the arena and
the budget, which a study sets per arm."""


def _value(argv, flag: str) -> str:
  return argv[len(argv) - 1 - argv[::-1].index(flag) + 1]


def _resolve(study_: Study, opts: Options) -> dict[str, TrainConfig]:
  """Every arm's config through the real parsers, in dependency order; each config is written
  to its run directory for the transfers that read it."""
  configs = {}
  for task in study.plan(study_, opts):
    argv = list(task.argv)
    if task.entry == "train":
      args = train.parse_train(argv)
      cfg = args.config
      cfg.validate()
      assert args.run == task.run_dir and cfg.env.arena == ARENAS[opts.arena]
    else:
      src_dir, src, cfg, hl, ll, run_dir, _, member = transfer.plan(argv)
      assert src_dir == os.path.join(opts.root, study_.name, task.source)
      assert run_dir == task.run_dir and member is None and cfg.env == src.env
      assert cfg.body == _value(argv, "--dst") and src.body == _value(argv, "--src")
      assert hl == (_value(argv, "--hl") if "--hl" in argv else "frozen")
      assert cfg.freeze_hl == (src.hierarchical and hl == "frozen")
      assert ll == (_value(argv, "--ll") if "--ll" in argv else
                    "fresh" if src.hierarchical else "finetune")
    os.makedirs(task.run_dir)  # for the transfers from it, a transfer's included
    configio.save(cfg, os.path.join(task.run_dir, "config.json"))
    assert cfg.member_seeds == SEEDS and cfg.seed == 0
    assert cfg.total_steps == study_.arm(task.arm).steps[opts.arena]
    flags = (*study_.arena_flags.get(opts.arena, ()), *study_.arm(task.arm).flags)
    if "--eval-every" in flags:  # the arm's own flag wins over the study's
      assert cfg.eval_every == int(_value(flags, "--eval-every"))
    configs[task.arm] = cfg
  return configs


RECORDED = ("ball-to-ant-gpu-h100-2026-12-23", "transfer-ant-ll-episode-gpu-h100-2026-12-23",
            "transfer-ant-ll-gpu-h200-2026-12-22", "ball-to-ant-warmup-gpu-h200-2026-12-23",
            "ball-to-ant-5-seeds-gpu-2026-12-24")
"""The results pages whose `runs.tgz` holds `transfer-ant-ll` runs made on the GPU."""
RESULTS = os.path.join(os.path.dirname(__file__), "..", "..", "results")


def _recorded_configs(page: str, study_name: str, tmp_path) -> dict[str, TrainConfig]:
  """Each arm's `config.json` in a results page's `runs.tgz`, by arm."""
  out = {}
  with tarfile.open(os.path.join(RESULTS, page, "runs.tgz")) as tar:
    for m in tar.getmembers():
      parts = m.name.split("/")
      if len(parts) == 3 and parts[0] == study_name and parts[2] == rundir.CONFIG_FILE:
        tar.extract(m, tmp_path / page, filter="data")
        out[parts[1]] = configio.load(TrainConfig, str(tmp_path / page / m.name))
  return out


def test_the_recorded_gpu_arms_still_resolve_to_the_configs_they_ran(tmp_path, monkeypatch):
  """Every `transfer-ant-ll` arm committed from the GPU resolves today (full arena, GPU machine
  defaults) to the config it ran with, but for its seeds, its env-step budget (sources and
  arms run on past it) and its evaluation cadence (the study's changed from 10 to 25 updates):
  a changed default, such as a ball -> ant transfer's `FALLING_LL`, must not change what a
  recorded arm means."""
  monkeypatch.setattr(train, "on_gpu", lambda: True)
  resolved = _resolve(studies.STUDIES["transfer-ant-ll"],
                      Options(seeds=SEEDS, arena="full", root=str(tmp_path / "root")))
  seen = set()
  for page in RECORDED:
    recorded = _recorded_configs(page, "transfer-ant-ll", tmp_path)
    assert recorded, page
    for arm, cfg in recorded.items():
      assert cfg.member_seeds in ((0, 1, 2), (3, 4))
      assert set(configio.differences(cfg, resolved[arm])) <= {"seed", "seeds", "total_steps",
                                                               "eval_every"}, (page, arm)
      seen.add(arm)
  assert {"scratch", "source-soft-k20", "frozen-soft-k20-fall", "frozen-soft-k20-episode",
          "finetuned-soft-k20-episode", "scripted-k20-episode"} <= seen


@pytest.mark.parametrize("arena,gpu", [("short", False), ("full", False), ("full", True)])
def test_every_study_resolves_through_the_real_parsers(tmp_path, monkeypatch, arena, gpu):
  monkeypatch.setattr(train, "on_gpu", lambda: gpu)
  configs = {name: _resolve(s, Options(seeds=SEEDS, arena=arena, root=str(tmp_path)))
             for name, s in studies.STUDIES.items()}
  ball = configs["fig4-damaged-ball"]
  assert ball["frozen-finetune"].freeze_hl and not ball["finetune-fresh"].freeze_hl
  assert (ball["flat-finetune"].agent, ball["flat-finetune"].body) == ("flat", "damaged-ball")
  assert ball["source"].total_steps == (24_000_000 if arena == "full" else 1_000_000)
  assert ball["scratch"].total_steps == (12_000_000 if arena == "full" else 1_000_000)
  soft_form = lambda c: (c.k, c.guide_form, c.ll_discount_mode, c.ll_boundary_discount,
                         c.hl.entropy_cost, c.hl.entropy_cost_final)
  # the paper's studies take the ball's defaults, hrljax.train.SOFT_HRL; the ant keeps its own
  assert {soft_form(ball[a]) for a in ("source", "scratch", "frozen-fresh", "finetune-fresh")
          } == {(20, "progress", "block", 0.5, 0.05, 0.001)}
  assert soft_form(configs["fig3"]["hrl-noguide-ball"]) == soft_form(ball["source"])
  assert soft_form(configs["fig3"]["hrl-ant"]) == (10, "average", "constant", 0.0, 0.01, None)
  assert (ball["flat-source"].k, ball["flat-source"].ll_discount_mode) == (10, "constant")
  ant = configs["fig4-damaged-ant"]
  assert {c.body for c in ant.values()} == {"ant", "ant-3legs", "ant-2legs", "ant-1leg"}
  assert ant["source"].total_steps == (120_000_000 if arena == "full" else 3_000_000)
  assert ant["ant-1leg-scratch"].total_steps == (60_000_000 if arena == "full" else 3_000_000)
  assert configs["fig4-ball-to-ant"]["frozen-fresh"].body == "ant"
  assert {(c.agent, c.body) for c in configs["fig3"].values()} == {
      (a, b) for a in ("hrl", "flat", "flat-minimap", "hrl-noguide") for b in ("ball", "ant")}
  k = configs["fig5-k"]
  assert {a: (c.k, c.unroll_length) for a, c in k.items()} == {
      "k1": (1, 40), "k5": (5, 40), "k10": (10, 40), "k20": (20, 40), "k50": (50, 50)}
  assert [c.guide_metric for c in configs["fig7-metric"].values()] == [
      "projection", "cosine", "euclidean"]
  nav = configs["hl-navigation"]
  form = {a: (c.guide_form, c.ll_discount_mode, c.hl.entropy_cost, c.hl.entropy_cost_final)
          for a, c in nav.items()}
  assert form["source"] == form["scratch"] == ("average", "constant", 0.01, None)
  assert form["source-progress"] == ("progress", "constant", 0.01, None)
  assert form["source-explore"] == ("average", "constant", 0.05, 0.001)
  assert form["source-block-explore"] == ("progress", "block", 0.05, 0.001)
  assert form["source-block-k20-explore"] == form["source-block-explore"]
  assert form["source-soft-k20-explore"] == form["source-block-explore"]
  assert configio.differences(nav["source-floor"], nav["source"]) == ["hl.entropy_floor"]
  assert nav["frozen-source-floor"].hl.entropy_floor == 1.0  # the transfer keeps its source's
  assert (nav["source-soft-k20-explore"].ll_boundary_discount,
          nav["frozen-source-soft-k20-explore"].ll_boundary_discount,
          nav["source-block-k20-explore"].ll_boundary_discount) == (0.5, 0.5, 0.0)
  assert (nav["source-block-k20-explore"].k, nav["source-block-k20-explore"].unroll_length,
          nav["frozen-source-block-k20-explore"].k) == (20, 40, 20)
  for name in ("source", "source-progress", "source-explore", "source-block-explore",
               "source-block-k20-explore"):
    moved = nav[f"frozen-{name}"]  # the fresh LL keeps its source's reward form and discount
    assert (moved.body, moved.freeze_hl) == ("damaged-ball", True)
    assert (moved.guide_form, moved.ll_discount_mode) == form[name][:2]
  # the soft transfer's same-settings control differs from it only in its HL's start
  assert configio.differences(nav["scratch-soft-k20-explore"],
                              nav["frozen-source-soft-k20-explore"]) == ["freeze_hl"]
  assert configio.differences(nav["finetune-source-soft-k20-explore"],
                              nav["frozen-source-soft-k20-explore"]) == ["freeze_hl"]
  assert (nav["scripted"].agent, nav["scripted"].body) == ("hrl-scripted", "damaged-ball")
  ant = configs["transfer-ant-ll"]["scripted"]
  assert (ant.agent, ant.body, ant.total_steps) == (
      "hrl-scripted", "ant", 60_000_000 if arena == "full" else 3_000_000)
  assert configs["transfer-ant-ll"]["frozen-progress"].guide_form == "progress"
  assert configs["transfer-ant-ll"]["frozen"].guide_form == "average"
  # the arms recorded without a cost of falling keep none; make transfer's ball -> ant has one
  assert [configs["transfer-ant-ll"][a].ll_fall_reward for a in (
      "frozen", "frozen-progress", "frozen-block", "frozen-block-fall")] == [0.0, 0.0, 0.0, -1.0]
  assert (configs["fig4-ball-to-ant"]["frozen-fresh"].ll_fall_reward,
          configs["fig4-ball-to-ant"]["scratch"].ll_fall_reward) == (-1.0, 0.0)
  soft = configs["transfer-ant-ll"]["frozen-soft-k20-fall"]  # the soft HL's k and discount
  assert (soft.body, soft.k, soft.ll_boundary_discount, soft.ll_fall_reward) == (
      "ant", 20, 0.5, -1.0)
  assert configio.differences(configs["transfer-ant-ll"]["scratch-soft-k20-fall"],
                              soft) == ["freeze_hl"]
  # the scripted HL over the same ant LL: no HL entropy schedule, as it trains no HL
  assert configio.differences(configs["transfer-ant-ll"]["scripted-soft-k20-fall"],
                              configs["transfer-ant-ll"]["scratch-soft-k20-fall"]) == [
                                  "agent", "hl.entropy_cost", "hl.entropy_cost_final"]
  # the default LL under the soft HL: the same ant runs but for the LL's discount and reward form
  episode = configs["transfer-ant-ll"]["frozen-soft-k20-episode"]
  assert (episode.k, episode.ll_discount_mode, episode.ll_boundary_discount,
          episode.guide_form, episode.ll_fall_reward) == (20, "constant", 0.0, "average", -1.0)
  assert configio.differences(configs["transfer-ant-ll"]["finetuned-soft-k20-episode"],
                              episode) == ["freeze_hl"]
  # the ant from scratch that pays for falling as the transferred ant LLs do, and no more
  assert configio.differences(configs["transfer-ant-ll"]["scratch-fall"],
                              configs["transfer-ant-ll"]["scratch"]) == ["ll_fall_reward"]
  assert configs["transfer-ant-ll"]["scratch-fall"].ll_fall_reward == episode.ll_fall_reward
  # and the same ant with its HL held back for 20M env steps instead of the GPU default's 5M
  assert configio.differences(configs["transfer-ant-ll"]["scratch-fall-warmup"],
                              configs["transfer-ant-ll"]["scratch-fall"]) == ["hl_warmup_steps"]
  assert configs["transfer-ant-ll"]["scratch-fall-warmup"].hl_warmup_steps == 20_000_000
  # or with its HL's entropy held near 1 nat, or its HL's horizon the whole episode
  assert configio.differences(configs["transfer-ant-ll"]["scratch-fall-floor"],
                              configs["transfer-ant-ll"]["scratch-fall"]) == ["hl.entropy_floor"]
  assert configs["transfer-ant-ll"]["scratch-fall-floor"].hl.entropy_floor == 1.0
  assert configio.differences(configs["transfer-ant-ll"]["scratch-fall-horizon"],
                              configs["transfer-ant-ll"]["scratch-fall"]) == ["hl.discount"]
  assert configs["transfer-ant-ll"]["scratch-fall-horizon"].hl.discount == 0.99
  # the damaged ants' source made from the ball: the finetuned ball -> ant arm with the LL's
  # return going on at the goal and a reward for the HL at the line, its HL then moved on as
  # fig4-damaged-ant's ant source's is, against the same scratch arms
  via = configs["fig4-damaged-ant-via-ball"]
  steps = ["total_steps"] if arena == "full" else []  # the short arena's budgets are the same
  assert configio.differences(via["ball-source"],
                              configs["transfer-ant-ll"]["source-soft-k20"]) == steps
  assert configio.differences(via["source"], episode) == ["freeze_hl", *steps]
  assert (via["source"].body, via["source"].freeze_hl) == ("ant", False)
  for legs in ("3legs", "2legs", "1leg"):
    body = f"ant-{legs}"
    frozen, finetuned = via[f"{body}-frozen-fresh"], via[f"{body}-finetune-fresh"]
    assert (frozen.body, frozen.freeze_hl, finetuned.freeze_hl) == (body, True, False)
    assert configio.differences(
        frozen, dataclasses.replace(via["source-goal-bootstrap-hl-reward"], body=body)) == [
        "freeze_hl", *steps]
    assert (frozen.ll_goal, frozen.hl_goal_reward) == ("bootstrap", 100.0)
    assert via[f"{body}-scratch"] == configs["fig4-damaged-ant"][f"{body}-scratch"]
  # whether the LL's return going on at the goal line keeps the ant crossing it: the source
  # trained on, and made again, with it, each beside the same without
  assert configio.differences(via["source-goal-bootstrap"], via["source"]) == ["ll_goal"]
  assert via["source-goal-bootstrap"].ll_goal == "bootstrap"
  # and with a reward for the HL at the goal line besides
  assert configio.differences(via["source-goal-bootstrap-hl-reward"],
                              via["source-goal-bootstrap"]) == ["hl_goal_reward"]
  assert configio.differences(via["continued-goal-bootstrap"], via["continued"]) == ["ll_goal"]
  assert configio.differences(via["continued"], via["source"]) == ["total_steps"]
  assert via["continued"].total_steps == (20_000_000 if arena == "full" else 1_000_000)
  assert via["source"].total_steps == (100_000_000 if arena == "full" else 3_000_000)
  assert via["ball-source"].total_steps == (24_000_000 if arena == "full" else 1_000_000)
  if arena == "full":  # evaluations cost the ant's calls more than training at every 10 updates
    assert episode.eval_every == configs["transfer-ant-ll"]["scratch"].eval_every == 25
    assert (configs["fig3"]["hrl-ant"].eval_every, configs["fig3"]["hrl-ball"].eval_every) == (
        25, 10)
  assert configio.differences(episode, soft) == ["guide_form", "ll_boundary_discount",
                                                 "ll_discount_mode"]
  assert configio.differences(configs["transfer-ant-ll"]["scratch-soft-k20-episode"],
                              episode) == ["freeze_hl"]
  assert configio.differences(configs["transfer-ant-ll"]["scripted-k20-episode"],
                              configs["transfer-ant-ll"]["scratch-soft-k20-episode"]) == [
                                  "agent", "hl.entropy_cost", "hl.entropy_cost_final"]


def test_tiny_flags_make_the_tiny_config(tmp_path):
  """The end-to-end study below trains `tiny_config`, so its arms share compiled functions."""
  argv = ["--seeds", "0", "1", "--total-steps", "160", "--arena", "short", *TINY_FLAGS]
  cfg = train.parse_train(argv).config
  assert configio.differences(cfg, tiny_config(seeds=(0, 1))) == []


def test_unknown_study_is_a_one_line_error(tmp_path, capsys):
  assert cli(study.main, ["fig9"]) == 2
  err = capsys.readouterr().err.strip().splitlines()
  assert err == [f"error: unknown study 'fig9'; studies: {', '.join(studies.STUDIES)}"]
  argv = ["fig3", "--arena", "short", "--jobs", "1", "--only", "hrl-x", "--budget-s", "1",
          "--root", str(tmp_path)]
  assert cli(study.main, argv) == 2
  assert "unknown arm(s) hrl-x of fig3" in capsys.readouterr().err


def _arm(name, source=None, steps=160):
  entry = "transfer" if source else "train"
  return Arm(name, entry, ("--body", "ball"), source=source, steps={"short": steps})


def test_studies_refuse_bad_definitions():
  with pytest.raises(ValueError, match="unknown source arm 'nope'"):
    Study("s", "", (_arm("a", source="nope"),))
  with pytest.raises(ValueError, match="cycle"):
    Study("s", "", (_arm("a", source="b"), _arm("b", source="a")))
  with pytest.raises(ValueError, match="repeat"):
    Study("s", "", (_arm("a"), _arm("a")))
  with pytest.raises(ValueError, match="unknown arm"):
    Study("s", "", (_arm("a"),), (Comparison("a", "b"),))


DEPS = Study("deps", "three arms", (_arm("t", source="s"), _arm("b"), _arm("s")),
             (Comparison("t", "b"),))


def test_dependency_order_puts_sources_first():
  assert [a.name for a in study.ordered(DEPS)] == ["s", "b", "t"]
  tasks = study.plan(DEPS, Options(seeds=(3, 4), root="r"))
  assert tasks[2].argv[:11] == ("--seeds", "3", "4", "--run", "r/deps/t", "--total-steps", "160",
                                "--ckpt", "r/deps/s", "--body", "ball")
  assert "--arena" not in tasks[2].argv and tasks[0].argv[7:9] == ("--arena", "short")


class FakeClock:
  """A clock that moves only when the scheduler sleeps."""

  def __init__(self):
    self.now = 0.0

  def __call__(self) -> float:
    return self.now

  def sleep(self, seconds: float) -> None:
    self.now += seconds


def _write_summary(task, complete: bool, steps: int) -> None:
  os.makedirs(task.run_dir, exist_ok=True)
  with open(os.path.join(task.run_dir, "summary.json"), "w") as f:
    json.dump({"complete": complete, "env_steps": steps, "seeds": list(task.seeds),
               "final_eval": {"success": 0.5}}, f)


@dataclasses.dataclass
class FakeArm:
  """Ends `duration` fake seconds after its start, or at its time budget (then incomplete),
  writing the summary a real run would `linger` seconds before it exits."""

  task: study.Task
  clock: FakeClock
  end: float
  complete: bool
  rc: int
  linger: float = 0.0

  def poll(self):
    if self.rc == 0 and self.clock.now >= self.end - self.linger:
      _write_summary(self.task, self.complete, self.task.steps if self.complete else 80)
    return None if self.clock.now < self.end else self.rc

  def last_line(self):
    return "boom" if self.rc else ""


class FakeLauncher:
  def __init__(self, clock, durations, rcs=None, linger=0.0):
    self.clock, self.durations, self.rcs, self.linger = clock, durations, rcs or {}, linger
    self.started = []  # (arm, start time, time budget)

  def __call__(self, task, budget_s):
    self.started.append((task.arm, self.clock.now, budget_s))
    d = self.durations[task.arm]
    end = self.clock.now + (d if budget_s is None else min(d, budget_s))
    return FakeArm(task, self.clock, end, budget_s is None or d <= budget_s,
                   self.rcs.get(task.arm, 0), self.linger)


def _schedule(tasks, launcher, clock, jobs, budget, lines, known=None):
  return study.schedule(tasks, launcher, jobs, budget, known=known, clock=clock,
                        sleep=clock.sleep, log=lines.append, poll_s=1.0)


def test_one_job_runs_sources_first_and_transfers_after(tmp_path):
  tasks = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"s": 10, "b": 10, "t": 10})
  out = _schedule(tasks, launch, clock, 1, Budget(), lines)
  assert launch.started == [("s", 0, None), ("b", 10, None), ("t", 20, None)]
  assert out == {"s": COMPLETE, "b": COMPLETE, "t": COMPLETE}
  assert lines[-1] == "all 3 arms complete"
  assert lines[0].startswith("[s] started (no time limit): train --seeds 0 1 --run ")
  assert ("[t] finished: complete at 160 env steps per member, held-out success 50% (member "
          "mean)") in lines


def test_parallel_jobs_start_a_transfer_when_its_source_ends(tmp_path):
  tasks = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"s": 10, "b": 30, "t": 5})
  out = _schedule(tasks, launch, clock, 2, Budget(), lines)
  assert launch.started == [("s", 0, None), ("b", 0, None), ("t", 10, None)]
  assert set(out.values()) == {COMPLETE}


CHAIN = Study("chain", "a source that is itself a transfer (fig4-damaged-ant-via-ball's ant)",
              (_arm("far", source="mid"), _arm("mid", source="s"), _arm("s"), _arm("b")))


def test_a_transfer_of_a_transfer_waits_for_both(tmp_path):
  tasks = study.plan(CHAIN, Options(seeds=(0,), root=str(tmp_path)))
  assert [t.arm for t in tasks] == ["s", "b", "mid", "far"]
  assert _value(tasks[3].argv, "--ckpt") == os.path.join(str(tmp_path), "chain", "mid")
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"s": 10, "b": 40, "mid": 10, "far": 5})
  out = _schedule(tasks, launch, clock, 3, Budget(), lines)
  assert launch.started == [("s", 0, None), ("b", 0, None), ("mid", 10, None),
                            ("far", 20, None)]
  assert set(out.values()) == {COMPLETE}


def test_a_transfer_waits_for_its_source_to_exit(tmp_path):
  """A source that has written its summary (complete) 3 s before it exits: when another arm
  ends in between (b at 8 s), the transfer still starts only once the source has ended."""
  tasks = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"s": 10, "b": 8, "t": 5}, linger=3.0)
  _schedule(tasks, launch, clock, 3, Budget(), lines)
  assert launch.started == [("s", 0, None), ("b", 0, None), ("t", 10, None)]
  assert [" ".join(x.split(" ")[:2]) for x in lines[2:5]] == [
      "[b] finished:", "[s] finished:", "[t] started"]


def test_the_budget_stops_arms_and_a_second_call_resumes(tmp_path):
  tasks = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"s": 10, "b": 80, "t": 10})
  budget = Budget(deadline=100.0, margin_s=30.0, min_start_s=60.0)
  out = _schedule(tasks, launch, clock, 1, budget, lines)
  # s gets 100 - 0 - 30 s and completes; b gets 60 s, too few for its 80; t would get 0.
  assert launch.started == [("s", 0, 70.0), ("b", 10, 60.0)]
  assert out == {"s": COMPLETE, "b": INCOMPLETE, "t": NO_TIME}
  assert "[b] finished: stopped at 80 of 160 env steps per member" in lines[-3]
  assert lines[-2] == "[t] not started: 0 s left"
  assert lines[-1] == ("incomplete: b (incomplete), t (no time); run the same command again "
                       "to resume")
  lines.clear()
  again = FakeLauncher(clock, {"b": 20, "t": 10})
  out = _schedule(tasks, again, clock, 1, Budget(deadline=clock.now + 200), lines)
  assert [a for a, _, _ in again.started] == ["b", "t"]
  assert out == {"s": SKIPPED, "b": COMPLETE, "t": COMPLETE}
  assert lines[0] == "[s] complete (160 env steps per member), skipped"


def test_a_failed_or_stopped_source_leaves_its_transfer_waiting(tmp_path):
  tasks = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"s": 10, "b": 10, "t": 10}, rcs={"s": 1})
  out = _schedule(tasks, launch, clock, 2, Budget(), lines)
  assert out == {"s": FAILED, "b": COMPLETE, "t": WAITING}
  assert "[s] failed (exit 1): boom" in lines
  assert "[t] waits: its source s is not complete (nor a transfer-only copy)" in lines
  # Only the transfer asked for (--only t), its source stopped by an earlier budget: it waits.
  _write_summary(tasks[0], False, 80)
  known = {t.arm: t for t in tasks}
  assert _schedule(tasks[2:], launch, clock, 1, Budget(), [], known) == {"t": WAITING}
  _write_summary(tasks[0], True, 160)
  assert _schedule(tasks[2:], launch, clock, 1, Budget(), [], known) == {"t": COMPLETE}


def test_an_incomplete_transfer_only_source_is_taken_as_it_is(tmp_path):
  """A source stopped at 80 of its 160 steps and kept as a transfer-only copy (as one committed
  under results/) is not run, and its transfer starts from it; of other seeds it is not."""
  tasks = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))
  source = tasks[0]
  _write_summary(source, False, 80)
  assert study.status(source) == INCOMPLETE
  with open(os.path.join(source.run_dir, "TRANSFER_ONLY"), "w") as f:
    json.dump({"copied_from": "elsewhere", "update": 1}, f)
  assert study.status(source) == study.AS_IS
  assert study.status(dataclasses.replace(source, seeds=(0, 2))) == INCOMPLETE
  clock, lines = FakeClock(), []
  launch = FakeLauncher(clock, {"b": 10, "t": 10})
  out = _schedule(tasks, launch, clock, 1, Budget(), lines)
  assert [a for a, _, _ in launch.started] == ["b", "t"]
  assert out == {"s": study.AS_IS, "b": COMPLETE, "t": COMPLETE}
  assert lines[0] == ("[s] a transfer-only copy at 80 of 160 env steps per member: it cannot "
                      "train on, and the arms that transfer from it take it as it is")
  assert lines[-1] == "all 3 arms complete but s, taken as transfer-only copies"


def test_complete_means_the_asked_steps_and_seeds(tmp_path):
  task = study.plan(DEPS, Options(seeds=(0, 1), root=str(tmp_path)))[1]
  assert study.status(task) == study.NOT_STARTED
  _write_summary(task, True, 80)
  assert study.status(task) == INCOMPLETE  # 80 of the asked 160 steps
  _write_summary(task, True, 240)
  assert study.status(task) == COMPLETE
  assert study.status(dataclasses.replace(task, seeds=(0, 2))) == INCOMPLETE


FAKE_ENTRY = textwrap.dedent('''
    import json, os, sys, time
    entry, argv = sys.argv[1], sys.argv[2:]
    value = lambda flag: argv[argv.index(flag) + 1]
    run, start = value("--run"), time.time()
    os.makedirs(run, exist_ok=True)
    src = json.load(open(os.path.join(value("--ckpt"), "summary.json"))) if "--ckpt" in argv \\
        else None
    sys.stderr.write("hrl-ball x2:  50%|#####     | 80/160 [00:01<00:01]\\r")
    sys.stderr.flush()
    print("training", os.path.basename(run), flush=True)
    time.sleep(0.5)
    if run.endswith("broken"):
      print("boom")
      sys.exit(3)
    json.dump({"complete": True, "env_steps": int(value("--total-steps")), "seeds": [0, 1]},
              open(os.path.join(run, "summary.json"), "w"))
    json.dump({"entry": entry, "argv": argv, "start": start, "end": time.time(),
               "mem": os.environ["XLA_PYTHON_CLIENT_MEM_FRACTION"], "source": src},
              open(os.path.join(run, "fake.json"), "w"))
    ''')


def test_processes_share_the_gpu_log_filtered_and_fail_alone(tmp_path):
  script = tmp_path / "fake_entry.py"
  script.write_text(FAKE_ENTRY)
  s = Study("procs", "", (_arm("source"), _arm("broken"), _arm("moved", source="source")))
  tasks = study.plan(s, Options(seeds=(0, 1), root=str(tmp_path / "runs")))
  launch = study.subprocesses(2, command=lambda entry: [sys.executable, str(script), entry],
                              memory=0.6)
  lines = []
  out = study.schedule(tasks, launch, 2, Budget(deadline=time.time() + 1000),
                       log=lines.append, poll_s=0.05)
  assert out == {"source": COMPLETE, "broken": FAILED, "moved": COMPLETE}
  assert "[broken] failed (exit 3): boom" in lines
  fake = {t.arm: json.load(open(os.path.join(t.run_dir, "fake.json")))
          for t in tasks if t.arm != "broken"}
  assert fake["source"]["mem"] == "0.300" and fake["moved"]["entry"] == "transfer"
  assert fake["moved"]["source"]["complete"] and fake["moved"]["start"] >= fake["source"]["end"]
  budget = float(_value(fake["source"]["argv"], "--time-budget-s"))
  assert 900 < budget <= 970
  log = open(tasks[0].log_path).read().splitlines()
  assert log[0].startswith("== ") and log[0].endswith(f"--time-budget-s {budget:.1f}")
  assert log[1:] == ["training source"]


def test_log_lines_drop_progress_bars_across_chunks():
  chunks = [b"run x\nbar: 10%|#   | 1/10\r", b"bar: 20%|##  | 2/10\rupdate 1  ", b"succ",
            b"ess 50% \xe2\x9c", b"\x93\n\n", b"done"]
  assert list(study.log_lines(chunks)) == ["run x", "update 1  success 50% \u2713", "done"]


def test_log_lines_stream():
  def output():
    yield b"first\nsec"
    raise AssertionError("read on before the first line was handed over")

  assert next(study.log_lines(output())) == "first"


STEPS = (0, 100_000, 200_000, 300_000)


def _fake_run(root, name, body, seeds, success, source=None, complete=True, seconds=None):
  """A run directory of a population: `success[i]` is member i's held-out success per
  evaluation at `STEPS`; the return is 100 x the success; `seconds`: the summary's."""
  d = os.path.join(root, name)
  os.makedirs(d)
  configio.save(TrainConfig(body=body, seeds=seeds, seed=seeds[0]), os.path.join(d, "config.json"))
  with open(os.path.join(d, "metrics.jsonl"), "w") as f:
    for i, member in enumerate(success):
      for u, (s, x) in enumerate(zip(STEPS, member)):
        f.write(json.dumps({"kind": "eval", "update": u, "env_steps": s, "member": i,
                            "success": x, "return": 100 * x, "length": 10,
                            "x_reached": 18 * x}) + "\n")
  with open(os.path.join(d, "summary.json"), "w") as f:
    json.dump({"complete": complete, "env_steps": STEPS[-1], "seeds": list(seeds),
               "device": "cpu", "wall_seconds": 200.0, **({"seconds": seconds} if seconds else {})},
              f)
  if source:
    with open(os.path.join(d, "source.json"), "w") as f:
      json.dump(source, f)


REPORTED = Study("rep", "A hand-written study.", (
    Arm("source", "train", steps={"short": 300_000}),
    Arm("scratch", "train", steps={"short": 300_000}),
    Arm("moved", "transfer", source="source", steps={"short": 300_000}),
    Arm("late", "train", steps={"short": 400_000})), (Comparison("moved", "scratch"),))


def test_report_of_hand_written_runs(tmp_path):
  opts = Options(seeds=(0, 1), root=str(tmp_path))
  root = os.path.join(opts.root, "rep")
  _fake_run(root, "source", "ball", (0, 1), [(0, 1, 1, 1), (0, 0, 0.5, 1)])
  _fake_run(root, "scratch", "damaged-ball", (0, 1), [(0, 0, 0.25, 0.25), (0, 0, 0, 0.5)])
  # Seed 0 at 100k (scratch: never); seed 1 at 200k (scratch at 300k: 0.67x, not <= 0.5x).
  _fake_run(root, "moved", "damaged-ball", (0, 1), [(0, 0.5, 1, 0.75), (0, 0, 0.5, 0.25)],
            seconds={"compile": 40.0, "updates": 59.0, "first_update": 1.0, "evaluations": 80.0,
                     "evaluations_count": 4, "checkpoints": 10.0, "other": 10.0})
  data = study.write_report(REPORTED, study.plan(REPORTED, opts), opts, str(tmp_path / "out"))
  moved = data["arms"]["moved"]["aggregate"]
  assert moved["steps_to_50"] == {"mean": 150_000, "std": 50_000, "min": 100_000,
                                  "max": 200_000, "reached": 2}
  assert moved["steps_to_90"]["reached"] == 1 and moved["final_success"]["mean"] == 0.5
  assert moved["final_rule_agreement"]["mean"] is None  # runs from before it was recorded
  assert data["arms"]["moved"]["curve"] == {"steps": list(STEPS), "mean": [0, 0.25, 0.75, 0.5],
                                            "min": [0, 0, 0.5, 0.25], "max": [0, 0.5, 1, 0.75]}
  assert data["arms"]["moved"]["x_curve"]["mean"] == pytest.approx([0, 4.5, 13.5, 9.0])
  assert moved["final_x_reached"] == {"mean": 9.0, "std": 4.5, "min": 4.5, "max": 13.5}
  assert data["arms"]["late"] == {"entry": "train", "source": None, "status": "not started",
                                  "target_steps": 400_000}
  (c,) = data["comparisons"]
  assert [(r["seed"], r["steps_to_50"], r["baseline_steps_to_50"], r["half"])
          for r in c["per_seed"]] == [(0, 100_000, None, True), (1, 200_000, 300_000, False)]
  # seed 0 against a scratch that never reached 50% in 300k: a ratio of at most 1/3
  assert [(r["ratio"], r["ratio_exact"], r["sooner"]) for r in c["per_seed"]] == [
      (pytest.approx(1 / 3), False, True), (pytest.approx(2 / 3), True, True)]
  assert (c["seeds_half"], c["seeds_sooner"]) == (1, 2)
  assert (c["median_ratio"], c["median_ratio_exact"]) == (pytest.approx(0.5), False)
  text = open(tmp_path / "out" / "table.md").read()
  assert ("| moved | transfer | damaged-ball | hrl | complete | 300,000 of 300,000 | "
          "150k [100k, 200k], 2 of 2 | 200k [200k, 200k], 1 of 2 | 200k [200k, 200k], 1 of 2 | "
          "50% [25%, 75%] | 50.0 [25.0, 75.0] |") in text
  assert "| scratch | train | damaged-ball | hrl | complete | 300,000 of 300,000 | 300k " \
         "[300k, 300k], 1 of 2 | never (0 of 2) |" in text
  assert "| late | train | - | - | not started | 0 | - | - | - | - |" in text
  assert "| moved | scratch | 1 | 200k | 300k | 0.67 | no | 4.5 / 9.0 at 300k |" in text
  assert "| moved | scratch | 0 | 100k | never | <= 0.33 | yes | 13.5 / 4.5 at 300k |" in text
  assert ("| **moved** | **scratch** | all | **sooner on 2 of 2** | | **median <= 0.50** | "
          "**1 of 2 seeds** | |") in text
  assert moved["steps_to_80"]["reached"] == 1
  assert ("| 1 | 200k / 300k, 100% (100) | 300k / never, 50% (50) | 200k / never, 25% (25) | - "
          "|") in text
  assert "| moved | 9.0 [4.5, 13.5] | 10 [10, 10] | - | - | - |" in text  # HL fields unrecorded
  assert "| late | - | - | - | - | - |" in text
  assert ("| moved | 200 | 40 s (20%) | 60 s (30%) | 80 s (40%), 4 | 10 s (5%) | 10 s (5%) |"
          in text)  # the only arm whose summary says where its time went
  assert "| source | 200 |" not in text
  assert os.path.getsize(tmp_path / "out" / "curves.png") > 10_000


def _merged(first: str, second: str, out) -> tuple[list[str], dict]:
  """`--report-only --merge` of the `rep` study's runs under `first` and `second` into `out`:
  the command line and the report's table.json."""
  argv = ["rep", "--arena", "short", "--jobs", "1", "--root", first,
          "--report-only", "--merge", second, "--out", str(out)]
  assert study.main(argv, {"rep": REPORTED}) == 0
  return argv, json.load(open(out / "table.json"))


def test_runs_of_other_seeds_under_other_roots_report_as_one_population(tmp_path, capsys):
  """Seeds 0-1 under one root and seed 2 under another (`--report-only --merge`): each arm's
  members by seed, its statistics, band and comparisons over all three; a run still
  incomplete in either makes the arm incomplete. Each root's runs are judged by their own
  seeds (here not `--seeds`' default)."""
  first, second = str(tmp_path / "a"), str(tmp_path / "b")
  for name, body, success in (("source", "ball", [(0, 1, 1, 1), (0, 0, 0.5, 1)]),
                              ("scratch", "damaged-ball", [(0, 0, 0.25, 0.25), (0, 0, 0, 0.5)]),
                              ("moved", "damaged-ball", [(0, 0.5, 1, 0.75), (0, 0, 0.5, 0.25)])):
    _fake_run(os.path.join(first, "rep"), name, body, (0, 1), success)
  _fake_run(os.path.join(second, "rep"), "source", "ball", (2,), [(0, 0, 1, 1)])
  _fake_run(os.path.join(second, "rep"), "scratch", "damaged-ball", (2,), [(0, 0, 0, 0)],
            complete=False)
  _fake_run(os.path.join(second, "rep"), "moved", "damaged-ball", (2,), [(0.5, 1, 1, 1)])
  out = tmp_path / "out"
  argv, data = _merged(first, second, out)
  moved = data["arms"]["moved"]
  assert data["seeds"] == [0, 1, 2] and moved["seeds"] == [0, 1, 2]
  assert [m["seed"] for m in moved["members"]] == [0, 1, 2]
  assert moved["aggregate"]["steps_to_50"] == {"mean": 100_000, "std": pytest.approx(81_649.66),
                                              "min": 0, "max": 200_000, "reached": 3}
  assert moved["curve"]["mean"] == pytest.approx([0.5 / 3, 0.5, 2.5 / 3, 2 / 3])
  assert moved["curve"]["min"] == [0, 0, 0.5, 0.25] and moved["curve"]["max"] == [0.5, 1, 1, 1]
  assert moved["status"] == "complete" and data["arms"]["scratch"]["status"] == "incomplete"
  assert data["arms"]["late"]["status"] == "not started"
  (c,) = data["comparisons"]
  assert [(r["seed"], r["steps_to_50"], r["baseline_steps_to_50"]) for r in c["per_seed"]] == [
      (0, 100_000, None), (1, 200_000, 300_000), (2, 0, None)]
  text = open(out / "table.md").read()
  assert f"Runs in `{first}/rep, {second}/rep`" in text
  assert ("| 2 | 200k / 200k, 100% (100) | never / never, 0% (0) | 0 / 100k, 100% (100) | - "
          "|") in text
  _fake_run(os.path.join(second, "rep"), "late", "damaged-ball", (1,), [(0, 0, 0, 0)])
  _fake_run(os.path.join(first, "rep"), "late", "damaged-ball", (0, 1), [(0, 0, 0, 0)] * 2)
  run = lambda a: study.main(a, {"rep": REPORTED})
  assert cli(run, argv) == 2
  assert capsys.readouterr().err.strip().splitlines() == [
      "error: arm late: seed(s) 1 in more than one of the merged runs"]
  assert cli(run, argv[:-5] + ["--merge", second]) == 2
  assert "--merge only reports: give --report-only too" in capsys.readouterr().err
  assert cli(run, [*argv[:-3], str(tmp_path / "c"), *argv[-2:]]) == 2
  assert f"--merge: no rep study under {tmp_path / 'c'}" in capsys.readouterr().err
  assert cli(run, [*argv, "--pack-policies"]) == 2
  assert "--pack-policies adds to a pack: give --pack OUT_DIR too" in capsys.readouterr().err
  assert cli(run, [*argv, "--pack-whole"]) == 2
  assert "--pack-whole adds to a pack: give --pack OUT_DIR too" in capsys.readouterr().err


def test_an_arm_that_ran_under_one_root_only_keeps_its_status(tmp_path):
  """A merged root without a run of an arm (its seeds ran under the other root alone) leaves
  the arm's status as its runs have it: complete, not incomplete."""
  first, second = str(tmp_path / "a"), str(tmp_path / "b")
  _fake_run(os.path.join(first, "rep"), "source", "ball", (0, 1), [(0, 1, 1, 1)] * 2)
  _fake_run(os.path.join(second, "rep"), "source", "ball", (2,), [(0, 0, 1, 1)])
  _fake_run(os.path.join(second, "rep"), "scratch", "damaged-ball", (2,), [(0, 0, 0, 0)])
  _, data = _merged(first, second, tmp_path / "out")
  assert data["arms"]["source"]["status"] == "complete"
  assert data["arms"]["scratch"]["status"] == "complete"
  assert data["arms"]["scratch"]["seeds"] == [2]
  assert data["arms"]["late"]["status"] == "not started"


def test_the_header_names_each_device_once():
  """A merged arm's devices come joined (H100 seeds 0-2 and H200 seeds 3-4 of one scratch arm);
  the header names each card once."""
  arms = [{"device": "NVIDIA H100 80GB HBM3"}, {"device": "NVIDIA H100 80GB HBM3, NVIDIA H200"},
          {"device": "NVIDIA H200"}, {"status": "not started"}, {"device": None}]
  assert study.device_names(arms) == ["NVIDIA H100 80GB HBM3", "NVIDIA H200"]


def test_archives_over_the_limit_come_in_parts_that_unpack(tmp_path):
  run = tmp_path / "root" / "s" / "a"
  os.makedirs(run / "checkpoints" / "3")
  (run / "config.json").write_text("{}")
  (run / "checkpoints" / "3" / "blob").write_bytes(np.random.default_rng(0).bytes(5000))
  add = lambda tar: tar.add(run, "s/a")
  parts = study.write_archive(str(tmp_path / "s-sources.tgz"), add, limit=2000)
  assert [os.path.basename(p) for p in parts] == [f"s-sources.tgz.part{i}" for i in range(3)]
  assert all(os.path.getsize(p) < 2000 for p in parts)
  (tmp_path / "new").mkdir()
  assert study.unpack(reversed(parts), str(tmp_path / "new"), log=lambda _: None) == ["s/a"]
  assert (tmp_path / "new" / "s" / "a" / "checkpoints" / "3" / "blob").read_bytes() == \
      (run / "checkpoints" / "3" / "blob").read_bytes()
  assert study.unpack(parts, str(tmp_path / "new"), log=lambda _: None) == []
  assert study.write_archive(str(tmp_path / "s-sources.tgz"), add) == [
      str(tmp_path / "s-sources.tgz")]  # under the default limit: one file, old parts gone
  assert sorted(os.listdir(tmp_path)) == ["new", "root", "s-sources.tgz"]


def test_unpack_names_each_runs_newest_checkpoint(tmp_path):
  """The log names the archive's newest checkpoint of a run it extracts, and the newest one
  already there of a run it keeps: an archive older than the run shows in the first lines."""
  run = tmp_path / "old" / "s" / "a"
  for update in (7, 12):
    os.makedirs(run / "checkpoints" / str(update))
  os.makedirs(tmp_path / "old" / "s" / "b")
  (tmp_path / "old" / "s" / "b" / "config.json").write_text("{}")
  add = lambda tar: (tar.add(run, "s/a"), tar.add(tmp_path / "old" / "s" / "b", "s/b"))
  archive = study.write_archive(str(tmp_path / "s-sources.tgz"), add)
  new, lines = tmp_path / "new", []
  new.mkdir()
  assert study.unpack(archive, str(new), log=lines.append) == ["s/a", "s/b"]
  assert lines == [f"unpacked {tmp_path}/s-sources.tgz: s/a (checkpoint 12), s/b into {new}"]
  os.makedirs(new / "s" / "a" / "checkpoints" / "40")
  lines.clear()
  assert study.unpack(archive, str(new), log=lines.append) == []
  assert lines == [f"unpacked {tmp_path}/s-sources.tgz: nothing new into {new}; kept what was "
                   "there: s/a (checkpoint 40), s/b"]


TINY = Study("tiny", "A tiny study: a source, a transfer from it and a run from scratch.", (
    Arm("source", "train", ("--body", "ball"), steps={"short": 160}),
    Arm("moved", "transfer", ("--src", "ball", "--dst", "ball", "--hl", "finetune"),
        source="source", steps={"short": 160}),
    Arm("scratch", "train", ("--body", "ball"), steps={"short": 160})),
    (Comparison("moved", "scratch"),))
"""Every arm has the config `tiny_config(seeds=(0, 1))` (a finetuned HL with a fresh LL on the
same body changes no field): the three share one entry of `hrljax.run.loop.compiled`, also the
one of `tests/hrl/test_population.py`'s population of two."""


def _files(root: str) -> dict[str, float]:
  return {os.path.join(d, f): os.path.getmtime(os.path.join(d, f))
          for d, _, fs in os.walk(root) for f in fs}


def test_a_tiny_study_end_to_end(tmp_path, capsys):
  """Two seeds, 160 env steps: a call whose budget stops both train arms after one update (the
  transfer waits), a call that resumes them and runs the transfer, and the command line, which
  skips all three, reports and packs (~2 min on 2 CPU cores with a warm compilation cache)."""
  root, opts = str(tmp_path / "runs"), Options(seeds=(0, 1), arena="short",
                                                root=str(tmp_path / "runs"), args=TINY_FLAGS)
  tasks = study.plan(TINY, opts)
  quick = Budget(deadline=100.0, margin_s=0.0, min_start_s=0.0)
  lines = []
  # 1. A budget of 0.01 s: each started arm stops after its first update (of two).
  out = study.schedule(tasks, study.in_process, 1, quick, clock=lambda: 99.99,
                       log=lines.append)
  assert out == {"source": INCOMPLETE, "scratch": INCOMPLETE, "moved": WAITING}
  source, moved, scratch = (os.path.join(root, "tiny", a) for a in ("source", "moved", "scratch"))
  assert json.load(open(os.path.join(source, "summary.json")))["env_steps"] == 80
  assert checkpoint.latest_update(os.path.join(source, "checkpoints")) == 1
  assert not os.path.exists(moved)
  _check_resume_pack(tmp_path, tasks, opts)
  # 2. No limit: both resume to the end and the transfer runs.
  out = study.schedule(tasks, study.in_process, 1, Budget(), log=lines.append)
  assert out == {"source": COMPLETE, "scratch": COMPLETE, "moved": COMPLETE}
  assert "resuming" in capsys.readouterr().out
  assert json.load(open(os.path.join(moved, "source.json")))["source_run"] == source
  for run in (source, moved, scratch):
    s = json.load(open(os.path.join(run, "summary.json")))
    assert s["complete"] and s["env_steps"] == 160 and s["seeds"] == [0, 1]
  # 3. The command line: everything is skipped (nothing rewritten), reported and packed.
  before = _files(os.path.join(root, "tiny"))
  argv = ["tiny", "--root", root, "--arena", "short", "--jobs", "1", "--seeds", "0", "1",
          "--args", " ".join(TINY_FLAGS), "--pack", str(tmp_path / "pack"), "--pack-policies"]
  assert study.main(argv, studies={"tiny": TINY}) == 0
  printed = capsys.readouterr().out
  assert "[source] complete (160 env steps per member), skipped" in printed
  assert "all 3 arms complete" in printed
  assert ("pack: source source (complete) for transfers only, update 2 without its optimiser "
          "states") in printed
  assert "pack: moved (complete) policies only, update 2" in printed
  after = _files(os.path.join(root, "tiny"))
  assert {p: t for p, t in after.items() if "/report/" not in p} == before
  _check_report(tmp_path, source, moved)
  _check_pack(tmp_path / "pack", source)
  _check_whole_pack(tmp_path, tasks)


def _check_whole_pack(tmp_path, tasks) -> None:
  """`--pack-whole`: the complete arms that are no source come with their full checkpoint
  (optimiser states too, no transfer-only mark), and no policies archive."""
  out = tmp_path / "pack-whole"
  files = study.pack(TINY, tasks, str(tmp_path / "runs" / "tiny" / "report"), str(out),
                     log=lambda _: None, policies=True, whole=True)
  resume = sorted(f for f in files if os.path.basename(f).startswith("tiny-resume.tgz"))
  assert resume and not [f for f in files if "policies" in f]  # two full checkpoints: 27 MB
  with tarfile.open(fileobj=io.BytesIO(b"".join(open(f, "rb").read() for f in resume))) as tar:
    names = tar.getnames()
  assert {n.split("/")[1] for n in names} == {"moved", "scratch"}
  assert "tiny/scratch/checkpoints/2" in names and "tiny/moved/checkpoints/2" in names
  assert not [n for n in names if n.endswith("TRANSFER_ONLY") or n.endswith("/.lock")]
  new = str(tmp_path / "whole-new")
  assert study.unpack(resume, new, log=lambda _: None) == ["tiny/moved", "tiny/scratch"]
  restored = checkpoint.latest_update(os.path.join(new, "tiny", "scratch", "checkpoints"))
  assert restored == 2


def _check_resume_pack(tmp_path, tasks, opts: Options) -> None:
  """Packed after the first call, both incomplete train arms come with their checkpoint (the
  source in the sources' archive, scratch in the resume archive) and unpack resumable on a
  fresh root, although `-runs.tgz` holds them too (without checkpoints)."""
  report, out, new = (str(tmp_path / d) for d in ("report1", "pack1", "new1"))
  study.write_report(TINY, tasks, opts, report)
  files = study.pack(TINY, tasks, report, out, log=lambda _: None)
  assert sorted(os.path.basename(f) for f in files) == [
      "curves.png", "table.json", "table.md", "tiny-resume.tgz", "tiny-runs.tgz",
      "tiny-sources.tgz"]
  with tarfile.open(os.path.join(out, "tiny-resume.tgz")) as tar:
    assert {n.split("/")[1] for n in tar.getnames()} == {"scratch"}
  archives = sorted(f for f in files if f.endswith(".tgz"))
  assert study.unpack(archives, new, log=lambda _: None) == ["tiny/scratch", "tiny/source"]
  for arm in ("scratch", "source"):
    assert checkpoint.latest_update(os.path.join(new, "tiny", arm, "checkpoints")) == 1


def _check_report(tmp_path, source: str, moved: str) -> None:
  data = json.load(open(tmp_path / "runs" / "tiny" / "report" / "table.json"))
  records = metrics.read(source)
  last = [metrics.evals(records, i)[-1] for i in (0, 1)]
  assert [r["env_steps"] for r in last] == [160, 160]
  agg = data["arms"]["source"]["aggregate"]
  assert agg["final_return"]["mean"] == pytest.approx(np.mean([r["return"] for r in last]))
  assert agg["final_return"]["min"] == pytest.approx(min(r["return"] for r in last))
  assert agg["final_success"]["mean"] == pytest.approx(np.mean([r["success"] for r in last]))
  assert data["arms"]["source"]["curve"]["steps"] == [0, 80, 160]
  assert [m["seed"] for m in data["arms"]["moved"]["members"]] == [0, 1]
  assert [r["seed"] for r in data["comparisons"][0]["per_seed"]] == [0, 1]
  text = open(tmp_path / "runs" / "tiny" / "report" / "table.md").read()
  ret, rule = agg["final_return"], agg["final_rule_agreement"]
  assert rule["mean"] == pytest.approx(np.mean([r["rule_agreement"] for r in last]))
  assert (f"| {ret['mean']:.1f} [{ret['min']:.1f}, {ret['max']:.1f}] | "
          f"{rule['mean']:.2f} [{rule['min']:.2f}, {rule['max']:.2f}] |") in text
  ent = agg["final_subgoal_entropy"]
  assert ent["max"] == pytest.approx(max(r["subgoal_entropy"] for r in last))
  assert agg["final_x_reached"]["min"] == pytest.approx(min(r["x_reached"] for r in last))
  assert f"| {ent['mean']:.2f} [{ent['min']:.2f}, {ent['max']:.2f}] |" in text


def _check_pack(pack, source: str) -> None:
  files = sorted(os.listdir(pack))
  assert files == ["curves.png", "table.json", "table.md", "tiny-policies.tgz", "tiny-runs.tgz",
                   "tiny-sources.tgz"]
  with tarfile.open(pack / "tiny-policies.tgz") as tar:  # the complete arms that are no source
    names = tar.getnames()
  assert {n.split("/")[1] for n in names} == {"moved", "scratch"}
  assert "tiny/moved/TRANSFER_ONLY" in names and "tiny/scratch/checkpoints/2" in names
  with tarfile.open(pack / "tiny-runs.tgz") as tar:
    names = tar.getnames()
  assert {n.split("/")[1] for n in names} == {"source", "moved", "scratch"}
  assert "tiny/moved/metrics.jsonl" in names and "tiny/scratch/summary.json" in names
  assert not [n for n in names if "/checkpoints" in n or "/tensorboard" in n]
  assert not [n for n in names if n.endswith("/.lock")]  # the runs' locks stay behind
  with tarfile.open(pack / "tiny-sources.tgz") as tar:
    names = tar.getnames()
  assert {n.split("/")[1] for n in names} == {"source"}
  assert {n.split("/")[3] for n in names if n.count("/") >= 3 and "/checkpoints/" in n} == {"2"}
  assert "tiny/source/metrics.jsonl" in names and "tiny/source/config.json" in names
  assert not [n for n in names if "/tensorboard" in n]
  assert checkpoint.latest_update(os.path.join(source, "checkpoints")) == 2
  _check_transfer_only(pack, source)


def _check_transfer_only(pack, source: str) -> None:
  """The complete source came packed for transfers alone: unpacked, its parameters,
  normalisers, key and update are the source's, its optimiser states zeros, and training
  refuses to resume it."""
  assert study.unpack([str(pack / "tiny-sources.tgz")], str(pack / "new"),
                      log=lambda _: None) == ["tiny/source"]
  copy = str(pack / "new" / "tiny" / "source")
  assert os.path.isfile(os.path.join(copy, rundir.TRANSFER_ONLY_FILE))
  cfg, a, _ = rundir.load_population(source)
  _, b, _ = rundir.load_population(copy)
  kept = lambda c: (c.hl.params, c.ll.params, c.rng, c.update)
  for x, y in zip(jax.tree.leaves(kept(a)), jax.tree.leaves(kept(b))):
    np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
  moments = jax.tree.leaves((b.hl.opt_state, b.ll.opt_state))
  assert moments and not any(np.any(m) for m in moments)
  assert any(np.any(m) for m in jax.tree.leaves(a.ll.opt_state))
  with pytest.raises(UserError, match="is a transfer-only copy"):
    rundir.check_run_dir(copy, cfg)


def test_a_baseline_that_never_reached_50_is_beaten_in_half_only_within_half_its_budget():
  # The GPU's hl-navigation study (2026-12-21): scratch never reached 50% in 12.04M env steps;
  # the frozen HL's seed 0 did at 3.28M (within half, whenever scratch gets there), seed 2 at
  # 10.65M (not shown: scratch might get there at 12.1M), seed 1 never.
  members = lambda steps: [{"seed": s, "steps_to_50": n} for s, n in enumerate(steps)]
  arm = {"members": members([3_280_000, None, 10_650_000]), "env_steps": 12_042_240}
  base = {"members": members([None, None, None]), "env_steps": 12_042_240}
  c = study.compare(arm, base, Comparison("frozen", "scratch"))
  assert [r["half"] for r in c["per_seed"]] == [True, False, False] and c["seeds_half"] == 1
  rows = study._comparison_rows(c)
  assert rows[0] == "| frozen | scratch | 0 | 3.28M | never | <= 0.27 | yes | - |"  # no x
  assert rows[1] == "| frozen | scratch | 1 | never | never | - | no | - |"
  assert rows[2] == "| frozen | scratch | 2 | 10.65M | never | <= 0.88 | not shown | - |"
  assert rows[3] == ("| **frozen** | **scratch** | all | **sooner on 2 of 3** | | "
                     "**median <= 0.88** | **1 of 3 seeds** | |")


def test_the_ball_to_ant_target_is_judged_against_a_scratch_that_never_reached_50():
  """Issue 17's ball -> ant target (sooner on >= 3 of 5 seeds, median <= 0.7x) on the H100's
  seeds 0-2 (results/ball-to-ant-gpu-h100-2026-12-23): the frozen soft HL at 40.96M, never and
  49.15M against a scratch that never reached 50% in 80.04M."""
  members = lambda steps: [{"seed": s, "steps_to_50": n} for s, n in enumerate(steps)]
  arm = {"members": members([40_960_000, None, 49_152_000]), "env_steps": 60_047_360}
  base = {"members": members([None, None, None]), "env_steps": 80_035_840}
  c = study.compare(arm, base, Comparison("frozen-soft-k20-episode", "scratch"))
  assert [r["ratio"] for r in c["per_seed"]] == [
      pytest.approx(0.5118, abs=1e-4), None, pytest.approx(0.6141, abs=1e-4)]
  assert (c["seeds_sooner"], c["seeds_half"]) == (2, 0)
  assert (c["median_ratio"], c["median_ratio_exact"]) == (pytest.approx(0.6141, abs=1e-4), False)
  # two seeds that never reach 50% of three: no median
  arm["members"][2]["steps_to_50"] = None
  assert study.compare(arm, base, Comparison("a", "b"))["median_ratio"] is None


def test_ratio_bounds_and_their_median():
  assert summarize.ratio_bound(100, 400, 800) == (0.25, True)
  assert summarize.ratio_bound(100, None, 800) == (0.125, False)
  assert summarize.ratio_bound(None, 400, 800) == (None, False)
  assert [summarize.sooner(*a) for a in ((100, 400, 800), (400, 400, 800), (800, None, 800),
                                         (900, None, 800), (None, None, 800))] == [
      True, False, True, False, False]
  assert summarize.median_ratio([(0.5, True), (0.25, True), (1.5, True)]) == (0.5, True)
  assert summarize.median_ratio([(0.5, True), (None, False)]) == (None, False)  # inf in the middle
  assert summarize.median_ratio([(0.5, True), (0.75, False), (None, False)]) == (0.75, False)
  assert summarize.median_ratio([]) == (None, False)


def test_x_reached_is_compared_where_both_have_trained():
  # The GPU's transfer-ant-ll (2026-12-22): scratch stopped at 30.06M, the frozen HL's arm ran
  # on to 56.6M with evaluations at other steps: each is read at its last one by 30.06M.
  frozen = [[0, 0.5], [29_491_200, 11.2], [30_310_400, 11.4], [56_606_720, 17.2]]
  scratch = [[0, 0.4], [30_064_640, 6.2]]
  assert study.x_at_equal_steps(frozen, scratch) == (30_064_640, 11.2, 6.2)
  assert study.x_at_equal_steps(scratch, frozen) == (30_064_640, 6.2, 11.2)
  assert study.x_at_equal_steps([], scratch) == (None, None, None)


def test_steps_given_with_only_leave_the_other_arms_budgets_alone(tmp_path):
  # The GPU's transfer-ant-ll call of 2026-12-22: `--only <transfer>,<scratch> --steps 30M` judged
  # their 24M source (its own budget 12M) by 30M, so it read as incomplete and the transfer waited.
  root = str(tmp_path)
  _fake_run(os.path.join(root, "tiny"), "source", "ball", (0, 1), [(0, 0, 1, 1)] * 2)  # 300k
  names = study.only_arms(TINY, "moved, scratch")
  assert names == {"moved", "scratch"}
  opts = Options(seeds=(0, 1), root=root, steps=400_000, steps_arms=names)
  tasks = study.plan(TINY, opts)
  assert {t.arm: t.steps for t in tasks} == {"source": 160, "moved": 400_000, "scratch": 400_000}
  assert study.status(tasks[0]) == COMPLETE
  every = study.plan(TINY, dataclasses.replace(opts, steps_arms=None))
  assert {t.steps for t in every} == {400_000} and study.status(every[0]) == INCOMPLETE
  with pytest.raises(UserError, match="unknown arm.s. late of tiny; arms: source, moved, scratch"):
    study.only_arms(TINY, "moved,late")


def test_a_merged_baseline_bounds_each_seed_by_its_own_budget(tmp_path):
  """Seeds 0-1's scratch trained to 300k, seed 2's (another root) to 100k, none reaching 50%:
  seed 2's arm at 200k is not sooner than a baseline that stopped at 100k (its ratio bound is
  200k / 100k, not 200k / 300k), and the arm's row gives the range of budgets."""
  first, second = str(tmp_path / "a"), str(tmp_path / "b")
  _fake_run(os.path.join(first, "rep"), "scratch", "damaged-ball", (0, 1), [(0, 0, 0, 0)] * 2)
  _fake_run(os.path.join(first, "rep"), "moved", "damaged-ball", (0, 1),
            [(0, 0, 1, 1), (0, 0, 1, 1)])
  _fake_run(os.path.join(second, "rep"), "scratch", "damaged-ball", (2,), [(0, 0)])
  _fake_run(os.path.join(second, "rep"), "moved", "damaged-ball", (2,), [(0, 0, 1, 1)])
  out = tmp_path / "out"
  _, data = _merged(first, second, out)
  (c,) = data["comparisons"]
  assert [(r["seed"], r["ratio"], r["sooner"]) for r in c["per_seed"]] == [
      (0, pytest.approx(2 / 3), True), (1, pytest.approx(2 / 3), True), (2, 2.0, False)]
  assert c["seeds_sooner"] == 2
  text = open(out / "table.md").read()
  assert "| scratch | train | damaged-ball | hrl | complete | 100,000-300,000 of 300,000 |" in text
