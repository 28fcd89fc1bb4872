"""experiments.time_to_solve: which evaluation solves a run, the watcher that stops a process
when it does, the command's refusals, and both phases with a stand-in
for the training process."""

import json
import os
import sys
import textwrap

import pytest

from experiments import time_to_solve
from hrljax.run import metrics
from hrljax.run.errors import cli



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


FAKE_TRAIN = r"""
import json, os, signal, sys, time
from hrljax.hrl.config import TrainConfig
from hrljax.run import cache, configio
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
run = sys.argv[sys.argv.index("--run") + 1]
folder = os.environ[cache.ENV_VAR]
warm = os.path.exists(os.path.join(folder, "entry"))
os.makedirs(folder, exist_ok=True)
open(os.path.join(folder, "entry"), "w").close()
os.makedirs(run)
configio.save(TrainConfig(seeds=(3, 4)), os.path.join(run, "config.json"))
json.dump({"device": "fake", "first_update_seconds": 0.5,
           "compile": {"seconds": 2.0 if warm else 30.0, "functions": {}}},
          open(os.path.join(run, "summary.json"), "w"))
with open(os.path.join(run, "metrics.jsonl"), "a") as f:
  for u in range(100):
    for m in range(2):
      f.write(json.dumps({"kind": "eval", "update": u, "env_steps": 10 * u, "member": m,
                          "success": min(u / 4, 1.0)}) + "\n")
    f.write(json.dumps({"kind": "train", "update": u + 1, "env_steps": 10 * u + 10,
                        "member": 0}) + "\n")
    f.flush()
    time.sleep(0.3)
"""


def test_both_phases_share_one_fresh_cache_and_stop_when_done(tmp_path, capsys):
  """`measure` with a stand-in for `hrljax.train` (a cache file marks a warm start): each run
  stops at the first evaluation whose members' mean (two, by the run's config) reaches the
  threshold, and reads its own summary."""
  script = tmp_path / "fake_train.py"
  script.write_text(FAKE_TRAIN)
  root = str(tmp_path / "tts")
  report = time_to_solve.measure(root, [], 0.5, 60.0, entry=(str(script),))
  cold, warm = report["cold"], report["warm"]
  assert cold["solved"] == {"update": 2, "env_steps": 20, "success": 0.5}
  assert 0 < cold["first_eval_s"] <= cold["solve_s"] < 30 and cold["compile_s"] == 30.0
  assert warm["solved"] == cold["solved"] and 0 < warm["first_eval_s"] <= warm["solve_s"] < 30
  assert warm["compile_s"] == 2.0 and warm["first_update_s"] == 0.5
  assert report["device"] == "fake"
  assert os.listdir(os.path.join(root, "cache")) == ["entry"]
  assert len(metrics.read(os.path.join(root, "warm"))) < 3 * 10
  lines = time_to_solve.describe(report)
  assert lines[0] == "fake:"
  for line, name, compile_s in ((lines[1], "cold", "30.0"), (lines[2], "warm", "2.0")):
    assert line.startswith(f"{name} cache: held-out success >= 50% after "), line
    assert "(20 env steps, update 2, 50%)" in line, line
    assert f"(compiles {compile_s} s), first update 0.5 s" in line, line
