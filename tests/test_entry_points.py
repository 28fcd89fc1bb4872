"""Bad input for every entry point (train, transfer, render, evaluate, bench, study): one line
on stderr, `error: ...`, exit status 2, no traceback, and nothing created or overwritten. The table
below is docs/reliability.md's list of bad inputs and what each gets."""

import hashlib
import os
import subprocess
import sys

import pytest

from experiments import study
from hrljax import evaluate, render, train, transfer
from hrljax.bench import cli as bench
from hrljax.run import configio, rundir
from hrljax.run.errors import cli

from tests.run.conftest import tiny_config

SRC = ["--src", "ball", "--dst", "ant", "--ckpt", "{src}"]
STUDY = ["fig3", "--arena", "short", "--jobs", "1"]

CASES = [
    ("train", ["--body", "octopus"], "unknown body 'octopus'; valid bodies: ball, damaged-ball"),
    ("train", ["--agent", "ppo"], "invalid choice 'ppo' for argument '--agent'. Expected one of"),
    ("train", ["--arena", "huge"], "unknown arena 'huge'; valid arenas: full, short"),
    ("train", ["--bogus", "1"], "Unrecognized options: --bogus, 1"),
    ("train", ["--total-steps", "0"], "total_steps must be at least 1, got 0"),
    ("train", ["--num-envs", "-4"], "num_envs must be at least 1, got -4"),
    ("train", ["--k", "0"], "k must be at least 1, got 0"),
    ("train", ["--ll.num-minibatches", "7"], "ll.num_minibatches=7 does not divide the 2560 LL "
     "samples of a rollout"),
    ("train", ["--seeds", "1", "1"], "seeds repeat: 1 1"),
    ("train", ["--time-budget-s", "-1", "--run", "{new}"], "--time-budget-s must be >= 0"),
    ("train", ["--run", "{broken}"], "cannot read {broken}/config.json: "),
    ("train", ["--run", "{notes}"], "{notes} is not a run directory (no config.json)"),
    ("train", ["--run", "{run}", "--seed", "5"], "{run} holds a run with a different config"),
    ("train", ["--run", "{file}"], "the run directory {file} is a file, not a directory"),
    ("train", ["--run", "{file}/run"], "cannot create the run directory {file}/run: {file} is a "
     "file"),
    ("transfer", ["--src", "octopus", "--dst", "ant"], "unknown src body 'octopus'"),
    ("transfer", ["--src", "ball", "--dst", "ant", "--agent", "ppo"], "unknown agent 'ppo'"),
    ("transfer", [*SRC, "--arena", "huge"], "invalid choice 'huge' for argument '--arena'"),
    ("transfer", [*SRC, "--bogus"], "Unrecognized options: --bogus"),
    ("transfer", [*SRC, "--hl", "thaw"], "unknown HL mode 'thaw'"),
    ("transfer", [*SRC, "--total-steps", "0"], "total_steps must be at least 1, got 0"),
    ("transfer", [*SRC, "--num-envs", "0"], "num_envs must be at least 1, got 0"),
    ("transfer", [*SRC, "--k", "-1"], "k must be at least 1, got -1"),
    ("transfer", [*SRC, "--ll.num-minibatches", "7"], "ll.num_minibatches=7 does not divide"),
    ("transfer", [*SRC, "--src-member", "x"], "argument --src-member: invalid int value: 'x'"),
    ("transfer", ["--src", "ball", "--dst", "ant"], "no hrl run of ball under runs/"),
    ("transfer", ["--src", "ball", "--dst", "ant", "--ckpt", "{new}"], "{new} is not a run "
     "directory (no config.json)"),
    ("transfer", ["--src", "ball", "--dst", "ant", "--ckpt", "{broken}"], "cannot read "
     "{broken}/config.json"),
    ("transfer", ["--src", "ball", "--dst", "ant", "--ckpt", "{flat}"], "{flat} is a flat run "
     "(flat), not an hrl source"),
    ("transfer", [*SRC, "--run", "{file}"], "the run directory {file} is a file"),
    ("transfer", [*SRC, "--run", "{file}/x"], "cannot create the run directory {file}/x"),
    ("render", ["--body", "octopus"], "unknown body 'octopus'"),
    ("render", ["--arena", "huge"], "invalid choice 'huge' for argument '--arena'"),
    ("render", ["--bogus"], "Unrecognized options: --bogus"),
    ("render", ["--steps", "0"], "steps and fps must be at least 1, got 0 and None"),
    ("render", ["--run", "{new}"], "run folder '{new}' does not exist"),
    ("render", ["--run", "{file}"], "run folder '{file}' is a file, not a folder"),
    ("render", ["--run", "{broken}"], "cannot load the agent of run '{broken}': cannot read"),
    ("render", ["--out", "{file}"], "the output folder {file} is a file"),
    ("evaluate", [], "Missing from hrljax.evaluate: --run STR"),
    ("evaluate", ["--run", "{new}"], "run folder '{new}' does not exist"),
    ("evaluate", ["--run", "{file}"], "run folder '{file}' is a file, not a folder"),
    ("evaluate", ["--run", "{run}", "--layouts", "test"], "unknown layout pool 'test'; valid: "
     "train, eval, fresh"),
    ("evaluate", ["--run", "{run}", "--episodes", "0"], "episodes must be at least 1, got 0"),
    ("evaluate", ["--run", "{run}", "--out", "{notes}"], "--out {notes} is a folder"),
    ("evaluate", ["--run", "{notes}"], "{notes} is not a run directory (no config.json)"),
    ("evaluate", ["--run", "{broken}"], "cannot read {broken}/config.json"),
    ("evaluate", ["--run", "{run}"], "cannot read the checkpoint of {run}: no readable "
     "checkpoint in {run}/checkpoints"),
    ("bench", ["--body", "octopus"], "unknown body 'octopus'"),
    ("bench", ["--arena", "huge"], "invalid choice 'huge' for argument '--arena'"),
    ("bench", ["--bogus"], "Unrecognized options: --bogus"),
    ("bench", ["--parts", "z"], "invalid choice 'z' for argument '--parts'"),
    ("bench", ["--num-envs", "0"], "num_envs must be positive, got (0,)"),
    ("bench", ["--steps", "0"], "steps must be at least 1, got 0"),
    ("bench", ["--num-envs", "12"], "(d) splits the envs into ll.num_minibatches=8"),
    ("bench", ["--out", "{file}/x"], "the --out folder {file} is a file, not a directory"),
    ("study", ["fig9"], "unknown study 'fig9'; studies: "),
    ("study", ["fig3", "--arena", "huge"], "argument --arena: invalid choice: 'huge'"),
    ("study", [*STUDY, "--bogus"], "unrecognized arguments: --bogus"),
    ("study", [*STUDY, "--seeds", "x"], "argument --seeds: invalid int value: 'x'"),
    ("study", [*STUDY, "--steps", "0"], "--steps must be at least 1, got 0"),
    ("study", [*STUDY, "--budget-s", "-5"], "--budget-s must be >= 0 (0: none), got -5.0"),
    ("study", [*STUDY, "--gpu-memory", "1.5"], "--gpu-memory must be in (0, 1], got 1.5"),
    ("study", [*STUDY, "--args", "--bogus 1"], "arm hrl-ball: Unrecognized options: --bogus, 1"),
    ("study", [*STUDY, "--args", "--agent ppo"], "arm hrl-ball: invalid choice 'ppo'"),
    ("study", [*STUDY, "--args", "--k 0"], "arm hrl-ball: k must be at least 1, got 0"),
    ("study", [*STUDY, "--args", "--ll.num-minibatches 7"], "arm hrl-ball: ll.num_minibatches=7 "
     "does not divide"),
    ("study", [*STUDY, "--root", "{file}"], "--root {file} is a file, not a directory"),
    ("study", [*STUDY, "--unpack", "{file}"], "cannot read the archive {file}: "),
]

MAINS = {"train": lambda argv: cli(train.main, argv),
         "transfer": lambda argv: cli(transfer.main, argv), "render": render.main,
         "evaluate": lambda argv: cli(evaluate.main, argv),
         "bench": bench.main, "study": lambda argv: cli(study.main, argv)}


def _fake_run(path: str, cfg) -> str:
  """A run directory with a config and an (empty) checkpoint folder."""
  os.makedirs(os.path.join(path, rundir.CHECKPOINT_DIR, "1"))
  configio.save(cfg, os.path.join(path, rundir.CONFIG_FILE))
  return path


@pytest.fixture
def world(tmp_path, monkeypatch) -> dict[str, str]:
  """A working directory holding a file, a run, a flat run, a run with a broken config and a
  folder of notes; `new` is a path that does not exist."""
  monkeypatch.chdir(tmp_path)
  (tmp_path / "a-file").write_text("mine")
  (tmp_path / "notes").mkdir()
  (tmp_path / "notes" / "todo.txt").write_text("mine")
  broken = tmp_path / "broken"
  broken.mkdir()
  (broken / rundir.CONFIG_FILE).write_text("{not json")
  return {"file": str(tmp_path / "a-file"), "notes": str(tmp_path / "notes"),
          "broken": str(broken), "new": str(tmp_path / "nowhere"),
          "run": _fake_run(str(tmp_path / "run"), tiny_config()),
          "src": _fake_run(str(tmp_path / "src"), tiny_config()),
          "flat": _fake_run(str(tmp_path / "flat"), tiny_config(agent="flat"))}


def _tree(root: str) -> dict[str, str]:
  """Every file and folder under `root` with its content's digest ('' for folders)."""
  out = {}
  for d, dirs, files in os.walk(root):
    out.update({os.path.join(d, n): "" for n in dirs})
    for n in files:
      with open(os.path.join(d, n), "rb") as f:
        out[os.path.join(d, n)] = hashlib.sha256(f.read()).hexdigest()
  return out


@pytest.mark.parametrize("entry, argv, message", CASES,
                         ids=[f"{e} {' '.join(a)}" for e, a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(entry, argv, message, world, capsys):
  argv = [a.format(**world) for a in argv]
  before = _tree(os.getcwd())
  assert MAINS[entry](argv) == 2
  err = capsys.readouterr().err
  assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
  assert message.format(**world) in err, err
  assert _tree(os.getcwd()) == before


def test_the_module_exits_2_with_one_line(tmp_path):
  """The same through `python -m` (what `make` runs), for a flag tyro refuses: the process's
  exit status and its whole stderr (the refusals of loop.py are seen so in test_faults.py)."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, os.environ.get("PYTHONPATH", "")]))
  done = subprocess.run([sys.executable, "-m", "hrljax.train", "--bogus", "1"], cwd=tmp_path,
                        env=env, capture_output=True, text=True, timeout=120)
  assert done.returncode == 2 and os.listdir(tmp_path) == []
  assert done.stderr == "error: Unrecognized options: --bogus, 1 (see --help)\n"
