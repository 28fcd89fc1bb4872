"""`hrljax.train`'s command line: the machine's defaults, then the body's (`SOFT_HRL`)."""

import dataclasses
import os

import pytest

from hrljax import train
from hrljax.hrl.config import TrainConfig
from hrljax.run import configio, rundir
from hrljax.run.errors import cli

SOFT = {"k": 20, "blocks_per_rollout": 2, "guide_form": "progress", "ll_discount_mode": "block",
        "ll_boundary_discount": 0.5, "hl.entropy_cost": 0.05, "hl.entropy_cost_final": 0.001}
CONSTANT = {"k": 10, "blocks_per_rollout": 4, "guide_form": "average",
            "ll_discount_mode": "constant", "ll_boundary_discount": 0.0, "hl.entropy_cost": 0.01,
            "hl.entropy_cost_final": None}


def _fields(cfg: TrainConfig) -> dict:
  get = lambda name: (getattr(cfg.hl, name[3:]) if name.startswith("hl.")
                      else getattr(cfg, name))
  return {name: get(name) for name in SOFT}


@pytest.mark.parametrize("argv, expected", [
    ([], SOFT),
    (["--body", "damaged-ball"], SOFT),
    (["--body", "ball", "--agent", "hrl-noguide"], SOFT),
    (["--agent", "hrl-scripted"], SOFT),
    (["--body", "ant"], CONSTANT),
    (["--body", "ant-1leg"], CONSTANT),
    (["--agent", "flat"], CONSTANT),
    (["--agent", "flat-minimap", "--body", "damaged-ball"], CONSTANT),
])
def test_a_hierarchical_agent_on_a_body_that_cannot_fall_takes_the_soft_settings(argv, expected):
  cfg = train.parse_train(argv, gpu=False).config
  cfg.validate()
  assert _fields(cfg) == expected
  assert cfg.unroll_length == 40


def test_a_given_flag_wins_and_its_partner_stays_the_dataclass_default():
  """A discount mode given keeps the boundary's default (0.5 acts in block mode only); an
  entropy cost given keeps it constant; every other soft setting still applies."""
  cfg = train.parse_train(["--ll-discount-mode", "constant", "--hl.entropy-cost=0.02",
                           "--k", "5"], gpu=False).config
  cfg.validate()
  assert _fields(cfg) == {**SOFT, "k": 5, "ll_discount_mode": "constant",
                          "ll_boundary_discount": 0.0, "hl.entropy_cost": 0.02,
                          "hl.entropy_cost_final": None}
  cfg = train.parse_train(["--ll_boundary_discount", "0.25", "--hl.entropy-cost-final", "None"],
                          gpu=False).config
  assert _fields(cfg) == {**SOFT, "ll_boundary_discount": 0.25, "hl.entropy_cost_final": None}


def test_the_constant_settings_as_flags_give_the_dataclass_defaults():
  """`experiments.studies.CONSTANT`, the arms recorded before the soft settings, pins a ball
  back to the ant's settings."""
  from experiments.studies import CONSTANT as FLAGS
  assert _fields(train.parse_train(list(FLAGS), gpu=False).config) == CONSTANT
  assert _fields(TrainConfig()) == CONSTANT


def test_given_reads_both_spellings_and_values():
  assert train.given(["--hl.entropy_cost", "1"], "--hl.entropy-cost")
  assert train.given(["--k=5"], "--k")
  assert not train.given(["--k-other", "5", "k"], "--k")


def test_a_ball_run_of_the_earlier_defaults_is_refused_with_the_flags_that_resume_it(
    tmp_path, capsys):
  """A run dir of the constant settings (a ball run before `SOFT_HRL`), resumed without flags:
  one line naming its own values as flags; with them the config is the run's own. A run that
  differs in anything else is left to `rundir.check_run_dir`'s message."""
  from experiments.studies import CONSTANT as FLAGS
  run = tmp_path / "old-ball"
  run.mkdir()
  old = train.parse_train(list(FLAGS), gpu=False).config
  configio.save(old, str(run / rundir.CONFIG_FILE))
  assert cli(train.main, ["--run", str(run)]) == 2
  (line,) = capsys.readouterr().err.strip().splitlines()
  flags = ("--k 10 --blocks-per-rollout 4 --guide-form average --ll-discount-mode constant "
           "--ll-boundary-discount 0 --hl.entropy-cost 0.01 --hl.entropy-cost-final None")
  assert line.startswith(f"error: {run} holds a run with other ") and f"its own, {flags} (" in line
  again = train.parse_train(["--run", str(run), *flags.split()], gpu=False).config
  assert configio.differences(old, again) == []
  train.check_earlier_defaults(str(run), again)
  train.check_earlier_defaults(str(run), dataclasses.replace(again, num_envs=8, k=20))
  assert sorted(os.listdir(run)) == [rundir.CONFIG_FILE]
