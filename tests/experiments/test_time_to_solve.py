"""experiments.time_to_solve: which evaluation solves a run, the watcher that stops a process
when it does, the command's refusals, and both phases of a tiny training end to end."""

import json
import os
import sys
import textwrap

import pytest

from experiments import time_to_solve
from hrljax.run import metrics
from hrljax.run.errors import cli

from tests.experiments.test_study import TINY_FLAGS


def _eval(update: int, member: int, success: float) -> dict:
  return {"kind": "eval", "update": update, "env_steps": 100 * update, "member": member,
          "success": success, "return": 0.0}


def test_solved_at_needs_every_members_evaluation_and_their_mean():
  records = [_eval(0, 0, 0.0), _eval(0, 1, 0.0),
             {"kind": "train", "update": 1, "env_steps": 100, "member": 0, "success": 1.0},
             _eval(2, 0, 1.0), _eval(2, 1, 0.6),   # mean 0.8
             _eval(4, 0, 1.0), _eval(4, 1, 0.9),   # mean 0.95
             _eval(6, 0, 1.0)]                     # member 1 not yet evaluated
  assert time_to_solve.solved_at(records, 0.9, 2) == {"update": 4, "env_steps": 400,
                                                      "success": pytest.approx(0.95)}
  assert time_to_solve.solved_at(records, 0.8, 2)["update"] == 2
  assert time_to_solve.solved_at(records, 0.0, 2)["update"] == 0
  assert time_to_solve.solved_at(records, 0.99, 2) is None
  alone = [r for r in records if r["member"] == 0 and r["kind"] == "eval"]
  assert time_to_solve.solved_at(alone, 1.0, 1)["update"] == 2
  assert time_to_solve.last_success(records, 2) == pytest.approx(0.95)
  assert time_to_solve.last_success([], 2) is None


def _fake_training(run_dir: str, updates: int, delay: float) -> list[str]:
  """A process that appends an eval record every `delay` s (success = update / 10) and exits 0
  on SIGTERM, as training does."""
  script = textwrap.dedent(f"""
      import json, os, signal, sys, time
      signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
      os.makedirs({run_dir!r}, exist_ok=True)
      with open(os.path.join({run_dir!r}, {metrics.METRICS_FILE!r}), "a") as f:
        for u in range({updates}):
          f.write(json.dumps({{"kind": "eval", "update": u, "env_steps": u, "member": 0,
                               "success": u / 10}}) + "\\n")
          f.flush()
          time.sleep({delay})
      """)
  return [sys.executable, "-c", script]


def test_watch_stops_the_process_when_its_run_is_solved(tmp_path):
  run_dir = str(tmp_path / "run")
  out = time_to_solve.watch(_fake_training(run_dir, 100, 0.3), run_dir, dict(os.environ), 60.0,
                            lambda rs: time_to_solve.solved_at(rs, 0.3, 1) is not None)
  assert out["exit"] == 0 and out["stopped_s"] is not None
  assert 0 < out["first_eval_s"] <= out["stopped_s"] < 30
  assert time_to_solve.solved_at(out["records"], 0.3, 1)["update"] == 3
  assert len(metrics.read(run_dir)) < 10   # stopped long before its 100 records


def test_watch_reports_a_run_that_ends_or_runs_out_of_time_unsolved(tmp_path):
  never = lambda rs: False
  ended = str(tmp_path / "ended")
  out = time_to_solve.watch(_fake_training(ended, 2, 0.0), ended, dict(os.environ), 60.0, never)
  assert out["exit"] == 0 and out["stopped_s"] is None and out["first_eval_s"] is not None
  assert len(out["records"]) == 2
  slow = str(tmp_path / "slow")
  out = time_to_solve.watch(_fake_training(slow, 100, 0.5), slow, dict(os.environ), 1.0, never)
  assert out["exit"] == 0 and out["stopped_s"] is None and len(out["records"]) < 10


@pytest.mark.parametrize("argv, says", [
    (["--threshold", "1.5"], "--threshold must be in [0, 1]"),
    (["--limit-s", "0"], "--limit-s must be positive"),
    (["--", "--run", "x"], "give the runs' folder as --root"),
])
def test_bad_requests_are_one_line_errors(argv, says, tmp_path, capsys):
  assert cli(time_to_solve.main, ["--root", str(tmp_path / "new"), *argv]) == 2
  err = capsys.readouterr().err.strip()
  assert says in err and "\n" not in err
  assert not os.path.exists(tmp_path / "new")


def test_an_existing_root_is_left_alone(tmp_path, capsys):
  (tmp_path / "kept.txt").write_text("mine")
  assert cli(time_to_solve.main, ["--root", str(tmp_path)]) == 2
  assert "exists: give a new --root" in capsys.readouterr().err
  assert os.listdir(tmp_path) == ["kept.txt"]


def test_both_phases_of_a_tiny_training(tmp_path, capsys):
  """Success >= 0 solves at the first evaluation; the warm run starts from the cache that the
  cold run filled; the report has every timing."""
  root, out = str(tmp_path / "tts"), str(tmp_path / "report.json")
  argv = ["--root", root, "--threshold", "0", "--limit-s", "300", "--out", out, "--",
          "--body", "ball", "--arena", "short", "--total-steps", "400", *TINY_FLAGS]
  assert cli(time_to_solve.main, argv) == 0
  report = json.load(open(out))
  cold, warm = report["cold"], report["warm"]
  assert cold["solved"] == {"update": 0, "env_steps": 0, "success": cold["solved"]["success"]}
  assert 0 < cold["first_eval_s"] <= cold["solve_s"]
  assert warm["first_eval_s"] > 0 and warm["first_update_s"] > 0
  assert os.listdir(os.path.join(root, "cache"))
  assert any(r["kind"] == "train" for r in metrics.read(os.path.join(root, "warm")))
  assert "held-out success >= 0% after" in capsys.readouterr().out
