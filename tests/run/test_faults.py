"""The faults around a training run (issue 20's matrix): kills, preemption signals, a second
process, damaged checkpoints, non-finite updates and the time budget. Every faulted run ends
bitwise as the uninterrupted `reference_run`; the process events happen to real processes."""

import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from experiments import determinism
from hrljax import load_policy, train
from hrljax.run import checkpoint, loop, metrics, rundir
from hrljax.run.errors import cli

from tests.hrl.test_nonfinite import poisoned
from tests.run.conftest import REFERENCE_UPDATES, tiny_config, tiny_flags

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LAST = REFERENCE_UPDATES
STEPS = str(LAST * 80)
quiet = lambda *_: None

CHILD = textwrap.dedent("""
    # A training process with one fault armed: python -c CHILD FAULT UPDATE MARKER -- FLAGS
    import dataclasses, json, os, signal, sys, time
    from hrljax import train
    from hrljax.run import loop, metrics
    from hrljax.run.errors import cli

    fault, update, marker = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    argv = sys.argv[sys.argv.index("--") + 1:]
    die = lambda: os.kill(os.getpid(), signal.SIGKILL)

    if fault == "kill-in-checkpoint":  # its files written, not yet renamed into place
      from orbax.checkpoint._src.path import atomicity
      finalize = atomicity.AtomicRenameTemporaryPath.finalize
      async def killing_finalize(self):
        if self.get_final().name == str(update):
          die()
        return await finalize(self)
      atomicity.AtomicRenameTemporaryPath.finalize = killing_finalize
    elif fault == "kill-in-metrics":  # half of update UPDATE's train record appended
      def killing_write(self, kind, u, env_steps, scalars, member=0):
        line = json.dumps({"kind": kind, "update": u, "env_steps": env_steps,
                           "member": member, **scalars}) + "\\n"
        self._file.write(line if kind != "train" or u != update else line[:len(line) // 2])
        self._file.flush()
        if kind == "train" and u == update:
          die()
      metrics.MetricsLog.write = killing_write
    elif fault == "hold-in-update":  # update UPDATE dispatched, then held there (MARKER made)
      compiled = loop.compiled
      def holding(cfg, placement=None):
        fns = compiled(cfg, placement)
        def update_fn(state):
          at = int(state.update) + 1
          out = fns.update(state)
          while at == update:
            open(marker, "w").close()
            time.sleep(1)
          return out
        return dataclasses.replace(fns, update=update_fn)
      loop.compiled = holding
    sys.exit(cli(train.main, argv))
""")


def _env() -> dict:
  return dict(os.environ, PYTHONPATH=os.pathsep.join(
      [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))


def _child(run: str, fault: str, update: int, marker: str) -> subprocess.Popen:
  """`hrljax.train` on `run` (toward the reference's end, evaluating only there) in a child
  process with `fault` armed at `update`; its stdout and stderr go to `<marker>.out` and
  `<marker>.err`."""
  argv = [sys.executable, "-c", CHILD, fault, str(update), marker, "--",
          *tiny_flags(total_steps=STEPS, eval_every="100", run=run)]
  with open(marker + ".out", "w") as out, open(marker + ".err", "w") as err:
    proc = subprocess.Popen(argv, env=_env(), stdout=out, stderr=err, text=True)
  proc.output = marker
  return proc


def _ended(proc: subprocess.Popen, timeout: float = 300) -> tuple[int, str]:
  """The child's exit status and stdout, once it ended without a traceback."""
  proc.wait(timeout=timeout)
  err = open(proc.output + ".err").read()
  assert "Traceback" not in err, err[-3000:]
  return proc.returncode, open(proc.output + ".out").read()


def _wait_for(path: str, proc: subprocess.Popen, timeout: float = 300) -> None:
  end = time.time() + timeout
  while not os.path.exists(path):
    if proc.poll() is not None or time.time() > end:
      proc.kill()
      raise AssertionError(f"{path} never appeared: {_ended(proc)[1][-3000:]}")
    time.sleep(0.05)


def _leaves(run_dir: str, update: int | None = None) -> dict[str, np.ndarray]:
  return checkpoint.leaves(os.path.join(run_dir, rundir.CHECKPOINT_DIR), update)


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
  assert a.keys() == b.keys()
  for path in a:
    np.testing.assert_array_equal(a[path], b[path], err_msg=path)


def _latest(run_dir: str) -> int | None:
  return checkpoint.latest_update(os.path.join(run_dir, rundir.CHECKPOINT_DIR))


def _train_updates(run_dir: str) -> list[int]:
  return [r["update"] for r in metrics.read(run_dir) if r["kind"] == "train"]


def _assert_ends_as_the_reference(run_dir: str, reference: str) -> None:
  """Parameters, optimiser states and key bitwise those of `reference`; one train record per
  update, each bitwise the reference's (besides timings and the window statistics, which
  follow the evaluation schedule)."""
  report = determinism.compare(run_dir, reference, skip=determinism.SCHEDULE_KEYS)
  assert report["params"]["bitwise"], report["params"]
  assert report["metrics"]["bitwise"], report["metrics"]
  assert _train_updates(run_dir) == list(range(1, REFERENCE_UPDATES + 1))


@dataclasses.dataclass(frozen=True)
class Faulted:
  """A child process that resumed a copy of a one-update run with one fault armed.

  Attributes:
    path: the run directory it trained in (what the next call resumes).
    run: a copy of that directory as the child left it.
    rc: its exit status (-9: killed).
    out: what it printed, stdout and stderr.
    ckpts: the names in its checkpoint folder when it ended.
    metrics_text: its metrics file when it ended.
    second: (exit status, stderr) of a second process asking for the run while the child
      held it (hold faults only).
  """

  path: str
  run: str
  rc: int
  out: str
  ckpts: tuple[str, ...]
  metrics_text: str
  second: tuple[int, str] | None = None


FAULTS = {"checkpoint": ("kill-in-checkpoint", 3), "metrics": ("kill-in-metrics", 3),
          "training": ("hold-in-update", LAST)}
"""Each child's fault and the update it strikes at."""


def _second_process(run: str) -> tuple[int, str, float]:
  t0 = time.time()
  done = subprocess.run([sys.executable, "-m", "hrljax.train",
                         *tiny_flags(total_steps=STEPS, run=run)], env=_env(),
                        capture_output=True, text=True, timeout=120)
  return done.returncode, done.stderr, time.time() - t0


def _outcome(proc: subprocess.Popen, run: str, second=None) -> Faulted:
  rc, out = _ended(proc)
  ckpts = tuple(sorted(os.listdir(os.path.join(run, rundir.CHECKPOINT_DIR))))
  text = open(os.path.join(run, metrics.METRICS_FILE)).read()
  snapshot = shutil.copytree(run, run + "-as-left")
  return Faulted(run, snapshot, rc, out, ckpts, text, second)


@pytest.fixture(scope="module")
def faulted(tmp_path_factory) -> dict[str, Faulted]:
  """Three processes side by side, each resuming its own copy of a one-update run (trained
  here) toward the reference's five updates with one fault armed: `kill -9` while checkpoint
  3 is written (its files written, not yet renamed into place); `kill -9` halfway through
  appending update 3's metrics; `kill -9` from here during update 5, after a second process
  asked for the same run."""
  root = tmp_path_factory.mktemp("faults")
  base = str(root / "base")
  loop.train(tiny_config(total_steps=80), base, log=quiet)
  procs, runs = {}, {}
  for name, (fault, update) in FAULTS.items():
    runs[name] = shutil.copytree(base, str(root / name))
    procs[name] = _child(runs[name], fault, update, str(root / f"{name}.marker"))
  out = {}
  _wait_for(str(root / "training.marker"), procs["training"])
  second = _second_process(runs["training"])
  procs["training"].kill()
  out["training"] = _outcome(procs["training"], runs["training"], second)
  for name in ("checkpoint", "metrics"):
    out[name] = _outcome(procs[name], runs[name])
  return out


def _resume(run: str) -> str:
  """`run` resumed here (the next call with the same RUN) to the reference's end."""
  loop.train(tiny_config(total_steps=int(STEPS), eval_every=100), run, log=quiet)
  return run


def test_kill_9_while_a_checkpoint_is_written(faulted, reference_run):
  f = faulted["checkpoint"]
  assert f.rc == -signal.SIGKILL and "Traceback" not in f.out
  assert [n for n in f.ckpts if n.startswith("3.")] and "3" not in f.ckpts  # half-saved
  assert _latest(f.run) == 2 and _train_updates(f.run) == [1, 2, 3]
  _assert_ends_as_the_reference(_resume(f.path), reference_run)


def test_kill_9_while_metrics_are_appended(faulted, reference_run):
  f = faulted["metrics"]
  assert f.rc == -signal.SIGKILL and _latest(f.run) == 2
  assert not f.metrics_text.endswith("\n") and f.metrics_text.count('"update": 3') == 1
  assert _train_updates(f.run) == [1, 2]  # the cut-short record left out
  _assert_ends_as_the_reference(_resume(f.path), reference_run)


def test_kill_9_during_a_training_step(faulted, reference_run):
  f = faulted["training"]
  assert f.rc == -signal.SIGKILL and _latest(f.run) == LAST - 1
  _assert_ends_as_the_reference(_resume(f.path), reference_run)


def test_a_second_process_is_refused_at_once_naming_the_holder(faulted):
  """While a training process holds the run, another asking for it exits 2 in one line naming
  the holder's pid, before compiling anything; the holder, killed with -9, leaves no stuck lock
  (the kill tests' runs resume)."""
  rc, err, seconds = faulted["training"].second
  pid = open(os.path.join(faulted["training"].run, ".lock")).read().strip()
  assert rc == 2 and seconds < 60
  assert err.strip().splitlines() == [
      f"error: {faulted['training'].path} is in use by process {pid}; "
      f"wait for it to end (or stop it) before training there"]


def test_one_config_trains_bitwise_alike_in_two_processes(faulted, reference_run):
  """Updates 2-4 trained by a child process (the one killed during update 5) against the same
  updates of the reference, trained in this one: checkpoint 4 and every metrics record
  bitwise equal (CPU)."""
  child = faulted["training"].run
  _assert_same(_leaves(child, LAST - 1), _leaves(reference_run, LAST - 1))
  assert _train_updates(child) == list(range(1, LAST))
  report = determinism.compare(child, reference_run, skip=determinism.SCHEDULE_KEYS)
  assert report["metrics"]["bitwise"] and report["metrics"]["compared"] > 60, report


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_checkpoints_at_the_next_update_boundary_and_exits_0(sig, tmp_path,
                                                                      reference_run,
                                                                      monkeypatch, capsys):
  """Preemption (SIGTERM) or Ctrl-C (SIGINT), sent to this process during update 3: the loop
  finishes that update, checkpoints, says so in one line and the command returns 0, with the
  previous handlers back; the same command then resumes, bitwise as the reference."""
  run = str(tmp_path / "run")
  write = metrics.MetricsLog.write

  def signalling(self, kind, update, *args, **kwargs):
    write(self, kind, update, *args, **kwargs)
    if kind == "train" and update == 3:
      os.kill(os.getpid(), sig)

  before = signal.getsignal(sig)
  monkeypatch.setattr(metrics.MetricsLog, "write", signalling)
  argv = tiny_flags(total_steps=STEPS, eval_every="100", run=run)
  assert cli(train.main, argv) == 0
  out = capsys.readouterr().out
  assert [line for line in out.splitlines() if sig.name in line] == [
      f"{sig.name}: stopped at update 3, the last checkpoint is update 3; resume with RUN={run}"]
  assert _latest(run) == 3 and signal.getsignal(sig) is before
  assert "done:" not in out
  assert cli(train.main, argv) == 0
  _assert_ends_as_the_reference(run, reference_run)


def test_time_budget_stops_evaluated_and_checkpointed_then_resumes(tmp_path, reference_run,
                                                                   capsys):
  run = str(tmp_path / "run")
  argv = tiny_flags(total_steps=STEPS, eval_every="100", run=run)
  for update in (1, 2):
    assert cli(train.main, [*argv, "--time-budget-s", "0"]) == 0
    assert f"time budget of 0 s spent at update {update}" in capsys.readouterr().out
    assert _latest(run) == update
    assert [r["update"] for r in metrics.read(run) if r["kind"] == "eval"][-1] == update
  assert cli(train.main, argv) == 0
  _assert_ends_as_the_reference(run, reference_run)


def _damage(folder: str, how: str) -> None:
  """Truncates the largest file of a checkpoint folder, overwrites it with as many zeros, or
  deletes its step metadata."""
  files = [os.path.join(d, f) for d, _, fs in os.walk(folder) for f in fs]
  largest = max(files, key=os.path.getsize)
  if how == "truncate":
    os.truncate(largest, os.path.getsize(largest) // 2)
  elif how == "zeros":
    open(largest, "r+b").write(bytes(os.path.getsize(largest)))
  else:
    os.remove(os.path.join(folder, "_CHECKPOINT_METADATA"))


def _unfinished_copy(reference_run: str, path: str) -> str:
  """A copy of the reference as if killed before its summary was written."""
  shutil.copytree(reference_run, path)
  os.remove(os.path.join(path, rundir.SUMMARY_FILE))
  return path


def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_one(tmp_path, reference_run,
                                                                   capsys):
  """A truncated newest checkpoint: resuming warns in one line, sets it aside and resumes from
  the previous one, ending bitwise as the reference; load_policy warns and uses the previous.
  With every checkpoint damaged: a one-line error naming the folder, no traceback."""
  run = _unfinished_copy(reference_run, str(tmp_path / "run"))
  ckpts = os.path.join(run, rundir.CHECKPOINT_DIR)
  _damage(os.path.join(ckpts, str(LAST)), "truncate")
  assert load_policy(run).update == LAST - 1
  err = capsys.readouterr().err.splitlines()
  assert len(err) == 1 and err[0].startswith(f"warning: checkpoint {ckpts}/{LAST}: ")
  lines = []
  loop.train(tiny_config(total_steps=int(STEPS), eval_every=100), run, log=lines.append)
  warned = [line for line in lines if line.startswith("warning")]
  assert warned == [f"{warned[0].split(';')[0]}; moved to {ckpts}-unreadable/{LAST}, resuming "
                    f"from update {LAST - 1}"] and "is damaged" in warned[0]
  _assert_ends_as_the_reference(run, reference_run)

  ruined = _unfinished_copy(reference_run, str(tmp_path / "ruined"))
  for step, how in ((LAST - 2, "truncate"), (LAST - 1, "zeros"), (LAST, "metadata")):
    _damage(os.path.join(ruined, rundir.CHECKPOINT_DIR, str(step)), how)
  capsys.readouterr()
  assert cli(train.main, tiny_flags(total_steps=STEPS, run=ruined)) == 2
  err = capsys.readouterr().err
  assert err.startswith(f"error: no readable checkpoint in {ruined}/checkpoints (3 tried; ")
  assert err.count("\n") == 1 and "Traceback" not in err
  assert sorted(os.listdir(os.path.join(ruined, rundir.CHECKPOINT_DIR))) == [
      str(u) for u in range(LAST - 2, LAST + 1)]


def test_nonfinite_updates_in_a_row_stop_the_run_with_its_checkpoint_intact(
    tmp_path, reference_run, monkeypatch, capsys):
  """Every update from 6 on turned non-finite (NaN LL weights fed in): each is skipped and
  counted, none is checkpointed, and the fifth in a row stops the run with a one-line error
  (exit 1) naming the last checkpoint, update 5, which is left bitwise as it was."""
  run = shutil.copytree(reference_run, str(tmp_path / "run"))
  before = _leaves(run)
  compiled = loop.compiled

  def poisoning(cfg, placement=None):
    fns = compiled(cfg, placement)
    return dataclasses.replace(fns, update=lambda state: fns.update(poisoned(state)))

  monkeypatch.setattr(loop, "compiled", poisoning)
  assert cli(train.main, tiny_flags(total_steps=str(20 * 80), eval_every="100", run=run)) == 1
  err = capsys.readouterr().err  # the progress bar's lines, then the error's
  assert "Traceback" not in err and err.endswith("\n") and err.splitlines()[-1] == (
      f"error: updates {LAST + 1}-{LAST + 5} of {run} all turned non-finite (NaN or infinite "
      f"loss, gradient or parameters) and were skipped; stopped with the last checkpoint, "
      f"update {LAST}, intact")
  assert _latest(run) == LAST
  _assert_same(_leaves(run), before)
  skipped = [r["skipped_updates"] for r in metrics.read(run)
             if r["kind"] == "train" and r["update"] > LAST]
  assert skipped == [1.0] * loop.MAX_SKIPPED_UPDATES


@pytest.mark.parametrize("name", ["config.json", ".lock"])
def test_a_lock_or_config_left_half_written_does_not_block_a_new_run(tmp_path, name):
  """A run killed before its first config was renamed into place (or holding only its lock)
  is still an empty run directory, not 'something that is not a run'."""
  run = tmp_path / "run"
  run.mkdir()
  (run / (name + ".tmp" if name == "config.json" else name)).write_text("")
  assert rundir.check_run_dir(str(run), tiny_config()) is False


def test_a_second_signal_interrupts_at_once():
  """The first SIGTERM or SIGINT is noted for the update boundary; a second one (an impatient
  Ctrl-C) interrupts at once, as KeyboardInterrupt (exit status 130 through `cli`); the
  handlers before (SIGINT's is SIG_IGN in a job a shell put in the background) come back."""
  before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
  with loop._StopOnSignals() as stop:
    os.kill(os.getpid(), signal.SIGTERM)
    assert stop.by == "SIGTERM"
    with pytest.raises(KeyboardInterrupt):
      os.kill(os.getpid(), signal.SIGINT)
  assert {s: signal.getsignal(s) for s in before} == before
