"""Studies as data, and the runner that trains, resumes, summarises and packs them.

    python -m experiments.study NAME [--seeds 0 1 2 3 4] [--budget-s 540] [--arena short|full]
        [--root runs/studies] [--jobs N] [--steps N] [--args "train flags"] [--out DIR]
        [--pack OUT_DIR [--pack-policies] [--pack-whole]] [--unpack TGZ ...] [--only arm,arm]
        [--report-only [--merge ROOT ...]] [--gpu-memory F]

A `Study` is a tuple of `Arm`s: each arm is one population run (one member per seed) of
`hrljax.train` or of `hrljax.transfer` from another arm's run, in `ROOT/NAME/<arm>`. The
studies of the paper are in `experiments/studies.py`.

One call runs every arm that is not complete yet, sources before the arms that transfer from
them, within a time budget (`--budget-s`, 0 for none): each arm started gets `--time-budget-s`
to stop (evaluated and checkpointed) before the call's deadline, no arm starts with less than
`MIN_START_S` left, and an arm whose source is not complete waits for a later call. A complete
arm is skipped, an incomplete one resumes: run the same command again until every arm is done.
An incomplete arm that is a transfer-only copy (one kept under results/ when the device time
ran out before it finished) cannot resume: it is not run, says so, and its transfers start
from it as it is.
With `--jobs 1` (the default on a CPU) the arms run one after the other in this process, so
arms of one config share its compiled functions; with more (4 on a GPU) each arm is a process
of its own with `XLA_PYTHON_CLIENT_MEM_FRACTION` set to share the GPU (`--gpu-memory`, 0.9 by
default, split evenly between them: give two studies run side by side 0.45 each), its output
(without progress bars) in `ROOT/NAME/<arm>.log`; a failing arm does not stop the others.
Processes share the host's cores while they compile: on one H100 host (16 cores, 3-member ball
populations) an arm compiled in 81-99 s alone, 130 s beside one other and 193 s among six, while
the GPU's throughput over all of them stayed about the same, so a call of a few minutes gets
most done with one or two arms at a time (results/hl-navigation-gpu-h100-2026-12-21).

After every call the report is written to `--out` (default `ROOT/NAME/report`): `table.md` and
`table.json` (per arm: steps to 50%, 80% and 90% held-out success and final success and return, as
mean and range over members, and what the walkers and HLs do at the last evaluation: x reached,
episode length, guiding reward per block, the HL's subgoal entropy and non-east share; per
comparison: each seed's steps to 50% against its baseline's; per seed: every arm) and
`curves.png` (held-out success and x reached, members' mean and range, a column per body).
`--pack OUT` also writes `NAME-runs.tgz` (every run without checkpoints and TensorBoard files,
and the logs) and `NAME-sources.tgz` (the arms other arms transfer from, with their newest
checkpoint: a complete source without its optimiser states, for transfers only, a third of the
size; an incomplete one whole, to resume) and `NAME-resume.tgz` (every other incomplete arm whole
with its newest checkpoint) to OUT, each split into `.partN` files under `PACK_LIMIT` bytes when
larger; with `--pack-policies` also `NAME-policies.tgz` (every other complete arm as a
transfer-only copy: its final policies, to render or evaluate where the checkpoint was not
trained); with `--pack-whole` the resume archive holds every other arm whole, complete or not,
so that a later call can run a complete arm on (`--only ARM --steps N`).
`--unpack` restores such archives under ROOT (runs already there are kept; a run in `-runs.tgz`
and in another archive comes from the other, with its checkpoint), so a later call on a fresh
machine resumes and transfers from them.
`--report-only --merge ROOT2 ...` reports the runs of other seeds of the same study under other
roots as members of the same arms (no seed twice): a population too large for one call (an ant
arm of 5 seeds at 60M env steps) runs as seeds 0-2 in one call and 3-4 in another, each under
its own root, and is reported as one.
"""

from __future__ import annotations

import argparse
import codecs
import dataclasses
import io
import itertools
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
import traceback
from typing import Callable, Iterable, Iterator, Literal, Mapping, Protocol

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from experiments.summarize import (half_verdict, median_ratio, ratio_bound, sooner,  # noqa: E402
                                  within_half, write_markdown)
from hrljax.run import lock, metrics  # noqa: E402
from hrljax.run.errors import ArgumentParser, UserError, check_writable_dir, cli  # noqa: E402
from hrljax.run.rundir import (CHECKPOINT_DIR, CONFIG_FILE, TRANSFER_ONLY_FILE,  # noqa: E402
                               load_config, read_summary)

ENTRIES = {"train": "hrljax.train", "transfer": "hrljax.transfer"}
"""The entry point of each kind of arm: its module (run as `python -m`)."""

ARENA_NAMES = ("short", "full")
DEFAULT_SEEDS = (0, 1, 2, 3, 4)
DEFAULT_BUDGET_S = 540.0
MARGIN_S = 30.0
"""Seconds an arm's time budget leaves before the call's deadline: its last update, evaluation,
checkpoint and exit."""
MIN_START_S = 60.0
"""No arm starts with a time budget below this."""
GPU_MEMORY = 0.9
"""The share of the GPU's memory that the processes of `--jobs N` split between them (the
default of `--gpu-memory`)."""
PACK_LIMIT = 16 * 2**20 - 2**16
"""Bytes a packed file stays under (16 MiB, less a margin)."""
PACK_FILES = 8
"""Files a pack may hold."""
REPORT_FILES = ("table.md", "table.json", "curves.png")


@dataclasses.dataclass(frozen=True)
class Arm:
  """One population run of a study.

  Attributes:
    name: its folder under the study's directory.
    entry: 'train' or 'transfer' (see `ENTRIES`).
    flags: its own flags of that entry point (body, agent, transfer modes, ...).
    source: the arm whose run a transfer starts from (passed as `--ckpt`); None for 'train'.
    steps: env steps per member, by arena name.
  """

  name: str
  entry: Literal["train", "transfer"]
  flags: tuple[str, ...] = ()
  source: str | None = None
  steps: Mapping[str, int] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Comparison:
  """Arm `arm` against arm `baseline`, seed by seed: steps to 50% held-out success."""

  arm: str
  baseline: str


@dataclasses.dataclass(frozen=True)
class Study:
  """A named set of arms, run over the same seeds, and the comparisons between them.

  Attributes:
    name: the study's folder under the runner's root.
    description: one paragraph: what it measures.
    arms: its runs.
    comparisons: the pairs the report compares.
    arena_flags: flags every arm gets on an arena (e.g. evaluation settings), by arena name.
  """

  name: str
  description: str
  arms: tuple[Arm, ...]
  comparisons: tuple[Comparison, ...] = ()
  arena_flags: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)

  def __post_init__(self):
    _check_arms(self.arms)
    names = {a.name for a in self.arms}
    for c in self.comparisons:
      if {c.arm, c.baseline} - names:
        raise ValueError(f"study {self.name}: comparison {c.arm} vs {c.baseline} names an "
                         f"unknown arm")

  def arm(self, name: str) -> Arm:
    """The arm called `name`."""
    return next(a for a in self.arms if a.name == name)

  @property
  def sources(self) -> tuple[str, ...]:
    """The arms other arms transfer from, in arm order."""
    used = {a.source for a in self.arms}
    return tuple(a.name for a in self.arms if a.name in used)


def _check_arms(arms: tuple[Arm, ...]) -> None:
  """Raises ValueError on repeated names, unknown entries, bad sources or a cycle."""
  names = [a.name for a in arms]
  if len(set(names)) != len(names):
    raise ValueError(f"arm names repeat: {' '.join(names)}")
  for a in arms:
    if a.entry not in ENTRIES:
      raise ValueError(f"arm {a.name}: unknown entry {a.entry!r}; valid: {', '.join(ENTRIES)}")
    if (a.entry == "transfer") != (a.source is not None):
      raise ValueError(f"arm {a.name}: a transfer needs a source arm and a train arm has none")
    if a.source is not None and a.source not in names:
      raise ValueError(f"arm {a.name}: unknown source arm {a.source!r}")
    if set(a.steps) - set(ARENA_NAMES):
      raise ValueError(f"arm {a.name}: steps for unknown arenas {sorted(set(a.steps))}")
  by_name = {a.name: a for a in arms}
  for arm in arms:
    seen, name = {arm.name}, arm.source
    while name is not None:
      if name in seen:
        raise ValueError(f"arms {', '.join(sorted(seen))} transfer from each other in a cycle")
      seen.add(name)
      name = by_name[name].source


def _depth(study: Study, arm: Arm) -> int:
  return 0 if arm.source is None else 1 + _depth(study, study.arm(arm.source))


def ordered(study: Study) -> tuple[Arm, ...]:
  """The arms in dependency order: every source before the arms that transfer from it, and
  among arms of one depth, sources first (others wait for them), else in study order."""
  sources = set(study.sources)
  keyed = [((_depth(study, a), a.name not in sources, i), a) for i, a in enumerate(study.arms)]
  return tuple(a for _, a in sorted(keyed, key=lambda x: x[0]))


@dataclasses.dataclass(frozen=True)
class Options:
  """What one call asks of every arm.

  Attributes:
    seeds: the population's seeds.
    arena: the arena name the budgets (and train arms) use.
    root: the folder that holds every study's folder.
    steps: env steps per member instead of the arms' own.
    steps_arms: the arms `steps` applies to (None: every arm); the others, the sources of a
      call's `--only` arms among them, keep their own budgets, so that they are judged complete
      by those.
    args: flags every arm gets last (override the study's).
  """

  seeds: tuple[int, ...] = DEFAULT_SEEDS
  arena: str = "short"
  root: str = "runs/studies"
  steps: int | None = None
  steps_arms: frozenset[str] | None = None
  args: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class Task:
  """One arm of one call: its entry point and arguments (without a time budget).

  Attributes:
    arm: the arm's name.
    entry: 'train' or 'transfer'.
    argv: the entry point's arguments.
    run_dir: the arm's run directory.
    source: the arm it transfers from, or None.
    steps: env steps per member it trains to.
    seeds: its population's seeds.
  """

  arm: str
  entry: str
  argv: tuple[str, ...]
  run_dir: str
  source: str | None
  steps: int
  seeds: tuple[int, ...]

  @property
  def log_path(self) -> str:
    """Where its process's output goes (`--jobs` > 1): `ROOT/NAME/<arm>.log`."""
    return self.run_dir + ".log"


def study_dir(study: Study, opts: Options) -> str:
  return os.path.join(opts.root, study.name)


def arm_steps(arm: Arm, opts: Options) -> int:
  """The env steps per member `arm` trains to on the options' arena.

  Raises:
    UserError: when the arm has no budget for that arena.
  """
  if opts.steps is not None and (opts.steps_arms is None or arm.name in opts.steps_arms):
    return opts.steps
  if opts.arena not in arm.steps:
    raise UserError(f"arm {arm.name} has no step budget for the {opts.arena} arena")
  return arm.steps[opts.arena]


def task_of(study: Study, arm: Arm, opts: Options) -> Task:
  """The arm's entry-point arguments: its run, seeds and steps (train arms: the arena;
  transfers: the source's run, whose arena they keep), the study's flags for the arena, the
  arm's own flags and the call's extra flags, in that order (later flags win)."""
  root = study_dir(study, opts)
  run_dir = os.path.join(root, arm.name)
  steps = arm_steps(arm, opts)
  argv = ["--seeds", *map(str, opts.seeds), "--run", run_dir, "--total-steps", str(steps)]
  if arm.entry == "train":
    argv += ["--arena", opts.arena]
  else:
    argv += ["--ckpt", os.path.join(root, arm.source)]
  argv += [*study.arena_flags.get(opts.arena, ()), *arm.flags, *opts.args]
  return Task(arm=arm.name, entry=arm.entry, argv=tuple(argv), run_dir=run_dir,
              source=arm.source, steps=steps, seeds=tuple(opts.seeds))


def plan(study: Study, opts: Options) -> tuple[Task, ...]:
  """Every arm's task, in dependency order (`ordered`)."""
  return tuple(task_of(study, arm, opts) for arm in ordered(study))


COMPLETE, INCOMPLETE, NOT_STARTED = "complete", "incomplete", "not started"
AS_IS = "transfer-only"
"""An incomplete run that is a transfer-only copy (`hrljax.run.rundir.transfer_only_copy`, e.g.
one committed under results/ after its device time ran out): it cannot train on, so it is never
resumed, and the arms that transfer from it take it as it is."""
USABLE = (COMPLETE, AS_IS)
"""The statuses of a source that its transfers may start from."""


def trained_steps(summary: dict) -> int:
  """The env steps per member a run's summary says it has trained (the fewest of its members
  where it lists them per member)."""
  return int(min(np.atleast_1d(summary.get("env_steps", 0))))


def status(task: Task) -> str:
  """COMPLETE when the run's summary says complete at the task's steps and seeds (or more
  steps), NOT_STARTED when it has no run directory, AS_IS when it is an incomplete
  transfer-only copy of the task's seeds, INCOMPLETE otherwise."""
  summary = read_summary(task.run_dir)
  if summary is None:
    return INCOMPLETE if os.path.isdir(task.run_dir) else NOT_STARTED
  seeds = summary.get("seeds", list(task.seeds)) == list(task.seeds)
  if summary.get("complete") and seeds and trained_steps(summary) >= task.steps:
    return COMPLETE
  as_is = seeds and os.path.exists(os.path.join(task.run_dir, TRANSFER_ONLY_FILE))
  return AS_IS if as_is else INCOMPLETE


class Handle(Protocol):
  """A started arm."""

  def poll(self) -> int | None:
    """Its exit status, or None while it runs."""

  def last_line(self) -> str:
    """The last line it printed (what a failure is reported with)."""


Launch = Callable[[Task, "float | None"], Handle]
"""Starts a task with a time budget in seconds (None: no limit)."""


def with_budget(task: Task, budget_s: float | None) -> list[str]:
  """The task's arguments with `--time-budget-s` when there is a budget."""
  extra = [] if budget_s is None else ["--time-budget-s", f"{max(budget_s, 0.0):.1f}"]
  return [*task.argv, *extra]


@dataclasses.dataclass(frozen=True)
class Done:
  """An arm that has already ended (run in this process)."""

  rc: int
  last: str = ""

  def poll(self) -> int:
    return self.rc

  def last_line(self) -> str:
    return self.last


def in_process(task: Task, budget_s: float | None) -> Done:
  """Runs the task in this process (`hrljax.train.main` or `hrljax.transfer.main`), so every
  arm of a config shares the compiled functions of `hrljax.run.loop.compiled`."""
  from hrljax import train, transfer
  main = {"train": train.main, "transfer": transfer.main}[task.entry]
  try:
    return Done(main(with_budget(task, budget_s)) or 0)
  except (UserError, ValueError, FileNotFoundError) as e:
    print(f"error: {e}", file=sys.stderr)
    return Done(2, f"error: {e}")
  except Exception as e:  # a crashing arm is reported; the independent arms still run
    traceback.print_exc()
    return Done(1, f"{type(e).__name__}: {e}")


PROGRESS_BAR = "%|"
"""What every redraw of a tqdm bar holds (`desc: 12%|███ | ...`)."""


def log_lines(chunks: Iterable[bytes]) -> Iterator[str]:
  """The lines of a process's output, split at carriage returns and newlines, without
  progress-bar redraws and blank lines."""
  decoder = codecs.getincrementaldecoder("utf-8")(errors="replace")
  rest = ""
  for chunk in itertools.chain(chunks, [None]):
    text = rest + (decoder.decode(chunk) if chunk is not None else decoder.decode(b"", True))
    parts = re.split(r"[\r\n]", text)
    rest = parts.pop() if chunk is not None else ""
    yield from (p.rstrip() for p in parts if p.strip() and PROGRESS_BAR not in p)


class Child:
  """An arm's process, its output copied (filtered by `log_lines`) into a log file."""

  def __init__(self, cmd: list[str], env: Mapping[str, str], log_path: str):
    self._log = open(log_path, "a")
    self._log.write(f"== {time.strftime('%Y-%m-%d %H:%M:%S')} {shlex.join(cmd)}\n")
    self._log.flush()
    self._last = ""
    try:
      self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    env=dict(env))
    except OSError:
      self._log.close()
      raise
    self._pump = threading.Thread(target=self._copy, daemon=True)
    self._pump.start()

  def _copy(self) -> None:
    out = self._proc.stdout
    for line in log_lines(iter(lambda: out.read1(1 << 16), b"")):
      self._log.write(line + "\n")
      self._log.flush()
      self._last = line

  def poll(self) -> int | None:
    rc = self._proc.poll()
    if rc is None:
      return None
    self._pump.join()
    if not self._log.closed:
      self._log.close()
    return rc

  def last_line(self) -> str:
    return self._last


def module_command(entry: str) -> list[str]:
  """`python -m <entry's module>` with this interpreter."""
  return [sys.executable, "-m", ENTRIES[entry]]


def subprocesses(jobs: int, command: Callable[[str], list[str]] = module_command,
                 memory: float = GPU_MEMORY) -> Launch:
  """A launcher of one process per task, each with `memory / jobs` of the GPU's memory
  (`XLA_PYTHON_CLIENT_MEM_FRACTION`, at most JAX's default 0.75)."""
  fraction = min(memory / jobs, 0.75)
  env = {**os.environ, "XLA_PYTHON_CLIENT_MEM_FRACTION": f"{fraction:.3f}",
         "PYTHONUNBUFFERED": "1"}

  def launch(task: Task, budget_s: float | None) -> Handle:
    os.makedirs(os.path.dirname(task.run_dir), exist_ok=True)
    try:
      return Child([*command(task.entry), *with_budget(task, budget_s)], env, task.log_path)
    except OSError as e:
      return Done(127, f"cannot start: {e}")

  return launch


@dataclasses.dataclass(frozen=True)
class Budget:
  """A call's time limit.

  Attributes:
    deadline: the clock time every arm must have stopped by (None: no limit).
    margin_s: what an arm's budget leaves before the deadline (`MARGIN_S`).
    min_start_s: the least budget an arm starts with (`MIN_START_S`).
  """

  deadline: float | None = None
  margin_s: float = MARGIN_S
  min_start_s: float = MIN_START_S

  def left(self, now: float) -> float | None:
    """The time budget of an arm started at `now` (None: no limit)."""
    return None if self.deadline is None else self.deadline - now - self.margin_s


# Outcomes of one call, per arm (besides COMPLETE and INCOMPLETE).
SKIPPED, FAILED, WAITING, NO_TIME = "skipped", "failed", "waiting for its source", "no time"


@dataclasses.dataclass
class _Calls:
  """The scheduler's mutable state: arms to start, arms running, and the outcomes."""

  pending: list[Task]
  running: dict[str, tuple[Task, Handle]]
  outcome: dict[str, str]


def schedule(tasks: tuple[Task, ...], launch: Launch, jobs: int, budget: Budget,
             known: Mapping[str, Task] | None = None, clock: Callable[[], float] = time.time,
             sleep: Callable[[float], None] = time.sleep, log: Callable[[str], None] = print,
             poll_s: float = 1.0) -> dict[str, str]:
  """Runs the tasks that are not complete, at most `jobs` at once, each only once its source
  is complete, none with less than the budget's `min_start_s` left.

  Args:
    tasks: the arms to run, in dependency order (`plan`).
    launch: starts one (`in_process`, `subprocesses(...)`, or a fake in tests).
    jobs: how many run at once.
    budget: the call's time limit.
    known: every arm of the study by name (sources not among `tasks` included).
    clock: the time now, in seconds.
    sleep: waits between polls of running arms.
    log: where the one-line reports go.
    poll_s: seconds between polls.

  Returns:
    Each task's outcome: SKIPPED (complete before), AS_IS (an incomplete transfer-only
    copy, not run), COMPLETE, INCOMPLETE (stopped by its budget), FAILED, WAITING (its source
    is neither complete nor a transfer-only copy) or NO_TIME (not started).
  """
  known = {t.arm: t for t in tasks} if known is None else known
  calls = _Calls(pending=[], running={}, outcome={})
  for t in tasks:
    state = status(t)
    if state == COMPLETE:
      calls.outcome[t.arm] = SKIPPED
      log(f"[{t.arm}] complete ({t.steps:,} env steps per member), skipped")
    elif state == AS_IS:
      calls.outcome[t.arm] = AS_IS
      steps = trained_steps(read_summary(t.run_dir) or {})
      log(f"[{t.arm}] a transfer-only copy at {steps:,} of {t.steps:,} env steps per member: "
          f"it cannot train on, and the arms that transfer from it take it as it is")
    else:
      calls.pending.append(t)
  while calls.pending or calls.running:
    _start_ready(calls, launch, jobs, budget, known, clock, log)
    if not calls.running:
      break
    _reap(calls, sleep, log, poll_s)
  _final_line(tasks, calls.outcome, log)
  return calls.outcome


READY, LATER, NEVER = "ready", "later", "never"


def _source_state(task: Task, calls: _Calls, known: Mapping[str, Task]) -> str:
  """READY when `task` may start (no source, or a complete one that has ended, or an
  incomplete transfer-only copy: `AS_IS`); LATER while its source is to run or running in this
  call (a process that has written its summary may still be exiting); NEVER when it cannot
  start (the source ended incomplete or failed, or is not run in this call)."""
  if task.source is None:
    return READY
  if task.source in calls.running or task.source in {t.arm for t in calls.pending}:
    return LATER
  return READY if status(known[task.source]) in USABLE else NEVER


def _start_ready(calls: _Calls, launch: Launch, jobs: int, budget: Budget,
                 known: Mapping[str, Task], clock, log) -> None:
  """Starts pending tasks in order while slots are free; tasks whose source cannot complete
  in this call wait, and once too little time is left none starts."""
  for task in list(calls.pending):
    if len(calls.running) >= jobs:
      return
    source = _source_state(task, calls, known)
    if source == LATER:
      continue
    calls.pending.remove(task)
    if source == NEVER:
      calls.outcome[task.arm] = WAITING
      log(f"[{task.arm}] waits: its source {task.source} is not complete (nor a transfer-only "
          f"copy)")
      continue
    left = budget.left(clock())
    if left is not None and left < budget.min_start_s:
      for t in [task, *calls.pending]:
        calls.outcome[t.arm] = NO_TIME
        log(f"[{t.arm}] not started: {max(left, 0):.0f} s left")
      calls.pending.clear()
      return
    limit = "no time limit" if left is None else f"time budget {left:.0f} s"
    log(f"[{task.arm}] started ({limit}): {task.entry} {shlex.join(task.argv)}")
    calls.running[task.arm] = (task, launch(task, left))


def _reap(calls: _Calls, sleep, log, poll_s: float) -> None:
  """Waits until at least one running arm has ended and records how each ended."""
  while True:
    ended = {name: rc for name, (_, h) in calls.running.items() if (rc := h.poll()) is not None}
    if ended:
      break
    sleep(poll_s)
  for name, rc in ended.items():
    task, handle = calls.running.pop(name)
    calls.outcome[name] = _ended(task, rc, handle, log)


def _ended(task: Task, rc: int, handle: Handle, log) -> str:
  if rc != 0:
    log(f"[{task.arm}] failed (exit {rc}): {handle.last_line() or 'no output'}")
    return FAILED
  summary = read_summary(task.run_dir) or {}
  steps = summary.get("env_steps", 0)
  success = summary.get("final_eval", {}).get("success")
  said = "" if success is None else f", held-out success {100 * success:.0f}% (member mean)"
  if status(task) == COMPLETE:
    log(f"[{task.arm}] finished: complete at {steps:,} env steps per member{said}")
    return COMPLETE
  log(f"[{task.arm}] finished: stopped at {steps:,} of {task.steps:,} env steps per "
      f"member{said}")
  return INCOMPLETE


def _final_line(tasks: tuple[Task, ...], outcome: dict[str, str], log) -> None:
  left = [t.arm for t in tasks if outcome.get(t.arm) not in (SKIPPED, COMPLETE, AS_IS)]
  as_is = [t.arm for t in tasks if outcome.get(t.arm) == AS_IS]
  if left:
    log(f"incomplete: {', '.join(f'{a} ({outcome[a]})' for a in left)}; run the same "
        f"command again to resume")
  elif as_is:
    log(f"all {len(tasks)} arms complete but {', '.join(as_is)}, taken as transfer-only "
        f"copies")
  else:
    log(f"all {len(tasks)} arms complete")


def _curve(records: list[dict], member: int, field: str) -> list[list[float]]:
  """One member's held-out evaluations of `field`: [[env steps, value], ...] in order."""
  return [[r["env_steps"], r[field]] for r in metrics.evals(records, member) if field in r]


def _band(curves: list[list[list[float]]]) -> dict[str, list]:
  """A held-out evaluation field at the evaluation steps every member has recorded it: mean,
  min and max.

  Args:
    curves: per member, [[env steps, value], ...] (`_curve`).
  """
  per = [{steps: value for steps, value in c} for c in curves]
  steps = sorted(set.intersection(*(set(p) for p in per))) if per else []
  table = np.array([[p[s] for s in steps] for p in per]).reshape(len(per), len(steps))
  pick = lambda f: f(table, axis=0).tolist() if steps else []
  return {"steps": steps, "mean": pick(np.mean), "min": pick(np.min), "max": pick(np.max)}


def _population(rows: list[dict]) -> dict:
  """What the members' rows (`arm_report`'s) say over all of them: statistics and bands."""
  return {"aggregate": metrics.aggregate(rows),
          "curve": _band([r["success_curve"] for r in rows]),
          "x_curve": _band([r["x_curve"] for r in rows])}


def arm_report(task: Task) -> dict:
  """What an arm's run says: status, steps, per member and over members (see
  `hrljax.run.metrics.aggregate`), and its held-out success band."""
  out = {"entry": task.entry, "source": task.source, "status": status(task),
         "target_steps": task.steps}
  if not os.path.isfile(os.path.join(task.run_dir, CONFIG_FILE)):
    return out
  cfg = load_config(task.run_dir)
  records = metrics.read(task.run_dir)
  rows = metrics.member_summaries(records, cfg.member_seeds)
  trained = max((r["env_steps"] for r in records), default=0)
  for row in rows:
    row["success_curve"] = _curve(records, row["member"], "success")
    row["x_curve"] = _curve(records, row["member"], "x_reached")
    row["env_steps"] = trained
  summary = read_summary(task.run_dir) or {}
  out.update({"body": cfg.body, "agent": cfg.agent, "seeds": list(cfg.member_seeds),
              "env_steps": trained,
              "device": summary.get("device"), "members": rows, **_population(rows)})
  if summary.get("seconds"):
    out["call_seconds"] = {"wall": summary["wall_seconds"], **summary["seconds"]}
  return out


def merge_reports(reports: list[dict], arm: str) -> dict:
  """One arm's reports (`arm_report`) from runs of other seeds (`--merge`) as one population:
  its members by seed, statistics and bands over all of them; complete when every run is (a
  root without a run of the arm adds nothing: the arm's other seeds ran only elsewhere).

  Raises:
    UserError: when two of the runs hold the same seed, or their bodies or agents differ.
  """
  started = [r for r in reports if r["status"] != NOT_STARTED] or reports
  statuses = {r["status"] for r in started}
  out = {k: reports[0][k] for k in ("entry", "source", "target_steps")}
  out["status"] = statuses.pop() if len(statuses) == 1 else INCOMPLETE
  found = [r for r in reports if "members" in r]
  if not found:
    return out
  seeds = [s for r in found for s in r["seeds"]]
  twice = sorted({s for s in seeds if seeds.count(s) > 1})
  if twice:
    raise UserError(f"arm {arm}: seed(s) {', '.join(map(str, twice))} in more than one of the "
                    "merged runs")
  kinds = sorted({f"{r['body']} {r['agent']}" for r in found})
  if len(kinds) > 1:
    raise UserError(f"arm {arm}: the merged runs differ in body or agent ({'; '.join(kinds)})")
  rows = sorted((m for r in found for m in r["members"]), key=lambda m: m["seed"])
  devices = sorted({r["device"] for r in found if r.get("device")})
  out.update({"body": found[0]["body"], "agent": found[0]["agent"], "seeds": sorted(seeds),
              "env_steps": max(r["env_steps"] for r in found),
              "device": ", ".join(devices) or None, "members": rows, **_population(rows)})
  return out


def tasks_in(study: Study, opts: Options, root: str) -> tuple[Task, ...]:
  """The study's tasks under `root` (`--merge`), each with the seeds its run holds (the
  options' where it has no run), so that its status is judged by them."""
  tasks = plan(study, dataclasses.replace(opts, root=root))
  def own(task: Task) -> Task:
    if not os.path.isfile(os.path.join(task.run_dir, CONFIG_FILE)):
      return task
    return dataclasses.replace(task, seeds=tuple(load_config(task.run_dir).member_seeds))
  return tuple(own(t) for t in tasks)


def x_at_equal_steps(a: list[list[float]], b: list[list[float]]
                     ) -> tuple[float | None, float | None, float | None]:
  """Two members' held-out x reached at the same point: the env steps of the earlier of their
  last evaluations, and each one's last evaluation at or before it.

  Args:
    a, b: [[env steps, x reached], ...] per evaluation, in order (`arm_report`'s `x_curve`).

  Returns:
    (env steps, a's x, b's x), or Nones when either has no evaluation.
  """
  if not a or not b:
    return None, None, None
  at = min(a[-1][0], b[-1][0])
  last = lambda curve: [x for steps, x in curve if steps <= at][-1]
  return at, last(a), last(b)


def compare(arm: dict, base: dict, c: Comparison) -> dict:
  """Per seed both arms have: steps to 50% of each, their ratio (or, against a baseline that
  never reached 50%, a bound above it: `experiments.summarize.ratio_bound`), whether the arm's
  are fewer (`sooner`) and at most half the baseline's (`within_half`: against a baseline that
  never reached 50%, at most half the env steps that seed's baseline trained: a merged baseline's
  runs may have trained for different budgets), and their x reached at equal env
  steps (`x_at_equal_steps`), which still tells them apart where neither reached 50%. Over the
  seeds: how many were sooner and within half, and the median ratio (`median_ratio`)."""
  mine = {m["seed"]: m for m in arm.get("members", [])}
  theirs = {m["seed"]: m for m in base.get("members", [])}
  rows = []
  for seed in [s for s in mine if s in theirs]:
    a, b = mine[seed]["steps_to_50"], theirs[seed]["steps_to_50"]
    trained = theirs[seed].get("env_steps", base.get("env_steps", 0))
    at, xa, xb = x_at_equal_steps(mine[seed].get("x_curve", []), theirs[seed].get("x_curve", []))
    bound, exact = ratio_bound(a, b, trained)
    rows.append({"seed": seed, "steps_to_50": a, "baseline_steps_to_50": b,
                 "ratio": bound, "ratio_exact": exact, "sooner": sooner(a, b, trained),
                 "half": within_half(a, b, trained), "verdict": half_verdict(a, b, trained),
                 "x_at_steps": at, "x_reached": xa, "baseline_x_reached": xb})
  median, median_exact = median_ratio([(r["ratio"], r["ratio_exact"]) for r in rows])
  return {"arm": c.arm, "baseline": c.baseline, "per_seed": rows,
          "seeds_half": sum(r["half"] for r in rows),
          "seeds_sooner": sum(r["sooner"] for r in rows), "seeds": len(rows),
          "median_ratio": median, "median_ratio_exact": median_exact}


def report_data(study: Study, tasks: tuple[Task, ...], opts: Options,
                merge: tuple[str, ...] = ()) -> dict:
  """The report of every arm and comparison, from whatever runs exist; with `merge` (other
  roots) the runs of every root, the options' first, each judged by its own seeds
  (`tasks_in`), join as one population per arm (`merge_reports`)."""
  if merge:
    parts = [tasks_in(study, opts, root) for root in (opts.root, *merge)]
    arms = {t.arm: merge_reports([arm_report(p[i]) for p in parts], t.arm)
            for i, t in enumerate(parts[0])}
  else:
    arms = {t.arm: arm_report(t) for t in tasks}
  roots = [study_dir(study, dataclasses.replace(opts, root=r)) for r in (opts.root, *merge)]
  held = sorted({s for r in arms.values() for s in r.get("seeds", [])})
  return {"study": study.name, "description": study.description, "arena": opts.arena,
          "seeds": held if merge and held else list(opts.seeds), "root": ", ".join(roots),
          "arms": {a.name: arms[a.name] for a in study.arms},
          "comparisons": [compare(arms[c.arm], arms[c.baseline], c) for c in study.comparisons]}


def fmt_steps(n: float | None) -> str:
  """Env steps in words: 'never' for None, else e.g. '160', '461k', '12.29M'."""
  if n is None:
    return "never"
  if n >= 1e6:
    return f"{n / 1e6:.2f}M"
  return f"{n / 1e3:.0f}k" if n >= 1e3 else f"{n:.0f}"


def _pct(x: float | None) -> str:
  return "-" if x is None else f"{100 * x:.0f}%"


def _spread(stats: dict, fmt: Callable) -> str:
  """'mean [min, max]' of a `metrics.aggregate` entry."""
  if stats["mean"] is None:
    return "-"
  return f"{fmt(stats['mean'])} [{fmt(stats['min'])}, {fmt(stats['max'])}]"


def _reached(stats: dict, members: int) -> str:
  if not stats["reached"]:
    return f"never (0 of {members})"
  return f"{_spread(stats, fmt_steps)}, {stats['reached']} of {members}"


def _trained(r: dict) -> str:
  """An arm's env steps per member; a range where its merged runs trained for different
  budgets (e.g. '60,047,360-80,035,840')."""
  steps = sorted({m.get("env_steps", r["env_steps"]) for m in r["members"]})
  return f"{steps[0]:,}" if len(steps) == 1 else f"{steps[0]:,}-{steps[-1]:,}"


def _arm_row(name: str, r: dict) -> str:
  if "aggregate" not in r:
    return f"| {name} | {r['entry']} | - | - | {r['status']} | 0 | - | - | - | - | - | - |"
  agg, p = r["aggregate"], r["aggregate"]["members"]
  ret = lambda x: f"{x:.1f}"
  return (f"| {name} | {r['entry']} | {r['body']} | {r['agent']} | {r['status']} | "
          f"{_trained(r)} of {r['target_steps']:,} | {_reached(agg['steps_to_50'], p)} | "
          f"{_reached(agg['steps_to_80'], p)} | {_reached(agg['steps_to_90'], p)} | "
          f"{_spread(agg['final_success'], _pct)} | "
          f"{_spread(agg['final_return'], ret)} | "
          f"{_spread(agg['final_rule_agreement'], lambda x: f'{x:.2f}')} |")


BEHAVIOUR = (("x_reached", "x reached (m)", lambda x: f"{x:.1f}"),
             ("length", "episode length (steps)", lambda x: f"{x:.0f}"),
             ("fall_share", "ended by a fall", _pct),
             ("guide_per_block", "guiding reward per block", lambda x: f"{x:.2f}"),
             ("subgoal_entropy", "HL subgoal entropy (nats)", lambda x: f"{x:.2f}"),
             ("non_east_share", "HL non-east share", _pct))
"""The behaviour table's columns: (`metrics.FINAL_FIELDS` field, heading, format)."""


SPENT = ("compile", "updates", "evaluations", "checkpoints", "other")
"""The time table's columns: `summary.json` `seconds` keys (updates include the first one's)."""


def _time_rows(arms: dict) -> list[str]:
  """Where each arm's last call spent its wall time (`call_seconds`), for the arms that say."""
  rows = []
  for name, r in arms.items():
    spent = r.get("call_seconds")
    if not spent:
      continue
    wall = spent["wall"]
    part = lambda v: f"{v:.0f} s ({100 * v / wall:.0f}%)" if wall else f"{v:.0f} s"
    values = {k: spent.get(k, 0.0) for k in SPENT}
    values["updates"] += spent.get("first_update", 0.0)
    cells = [part(values[k]) for k in SPENT]
    cells[2] += f", {spent.get('evaluations_count', 0)}"
    rows.append(f"| {name} | {wall:.0f} | {' | '.join(cells)} |")
  if not rows:
    return []
  return ["", "### Where each arm's last call spent its wall time", "",
          "Seconds (share of the call's wall) from each run's `summary.json`; evaluations: "
          "held-out episodes, their records and the curve, then how many.", "",
          f"| arm | wall (s) | {' | '.join(SPENT)} |",
          "|---|---:|" + "---|" * len(SPENT), *rows]


def _behaviour_row(name: str, r: dict) -> str:
  agg = r.get("aggregate")
  cells = [_spread(agg[f"final_{k}"], fmt) if agg else "-" for k, _, fmt in BEHAVIOUR]
  return f"| {name} | {' | '.join(cells)} |"


def _comparison_rows(c: dict) -> list[str]:
  rows = []
  for r in c["per_seed"]:
    ratio = _ratio(r["ratio"], r["ratio_exact"])
    x = ("-" if r.get("x_at_steps") is None else
         f"{r['x_reached']:.1f} / {r['baseline_x_reached']:.1f} at {fmt_steps(r['x_at_steps'])}")
    rows.append(f"| {c['arm']} | {c['baseline']} | {r['seed']} | {fmt_steps(r['steps_to_50'])} "
                f"| {fmt_steps(r['baseline_steps_to_50'])} | {ratio} | {r['verdict']} | {x} |")
  median = c["median_ratio"]
  rows.append(f"| **{c['arm']}** | **{c['baseline']}** | all | **sooner on {c['seeds_sooner']} "
              f"of {c['seeds']}** | | **median {_ratio(median, c['median_ratio_exact'])}** | "
              f"**{c['seeds_half']} of {c['seeds']} seeds** | |")
  return rows


def _ratio(value: float | None, exact: bool) -> str:
  """A ratio of steps to 50%, '<= x' where it is a bound above (`ratio_bound`), '-' where the
  arm never reached 50% (or, as a median, on more than half the seeds)."""
  return "-" if value is None else f"{value:.2f}" if exact else f"<= {value:.2f}"


def _seed_rows(data: dict) -> list[str]:
  names = list(data["arms"])
  rows = [f"| seed | {' | '.join(names)} |", "|---:|" + "---|" * len(names)]
  for seed in data["seeds"]:
    cells = []
    for name in names:
      m = next((m for m in data["arms"][name].get("members", []) if m["seed"] == seed), None)
      ok = m is not None and m["final_eval"]
      cells.append(_seed_cell(m) if ok else "-")
    rows.append(f"| {seed} | {' | '.join(cells)} |")
  return rows


def _seed_cell(member: dict) -> str:
  """One member's cell of the per-seed table, e.g. '9.83M / 11.47M, 98% (951)'."""
  final = member["final_eval"]
  ret = f" ({final['return']:.0f})" if "return" in final else ""
  return (f"{fmt_steps(member['steps_to_50'])} / {fmt_steps(member['steps_to_80'])}, "
          f"{_pct(final['success'])}{ret}")


def device_names(arms: Iterable[dict]) -> list[str]:
  """The devices the arms' runs trained on, each once: an arm merged from several roots names
  its devices joined by ', ' (`merge_reports`)."""
  return sorted({d for r in arms if r.get("device") for d in r["device"].split(", ")})


def markdown(data: dict) -> str:
  """The report as markdown: the arms, the comparisons and the per-seed table."""
  devices = device_names(data["arms"].values())
  lines = [f"# {data['study']} ({data['arena']} arena, seeds "
           f"{' '.join(map(str, data['seeds']))}; {', '.join(devices) or 'no runs yet'})", "",
           data["description"], "",
           f"Runs in `{data['root']}`. Held-out success: greedy evaluations on held-out "
           "layouts. Steps to a level: mean [min, max] over the members that reached it, and how "
           "many did; final success, return and HL rule agreement (the share of blocks "
           "asking for the scripted HL's subgoal): the last evaluation, mean [min, max] over "
           "members.", "",
           "| arm | entry | body | agent | status | env steps per member | steps to 50% "
           "| steps to 80% | steps to 90% | final success | final return | HL rule agreement |",
           "|---|---|---|---|---|---:|---|---|---|---|---|---|",
           *(_arm_row(name, r) for name, r in data["arms"].items())]
  lines += ["", "### What the walkers and the HLs do, at the last evaluation", "",
            "Mean [min, max] over members: the furthest x of a held-out episode (start 0, "
            "goal at the arena's end), its length (it ends at the time limit, on success or "
            "on a fall), the share of episodes that ended by a fall (the walker's bounds: "
            "the Ant's torso too low, too high or flipped), the guiding reward per block in "
            "the run's own form, and the greedy HL's choices over the episodes' blocks "
            "(uniform: 2.08 nats; non-east: none of south-east, east, north-east).", "",
            f"| arm | {' | '.join(h for _, h, _ in BEHAVIOUR)} |",
            "|---|" + "---|" * len(BEHAVIOUR),
            *(_behaviour_row(name, r) for name, r in data["arms"].items())]
  if data["comparisons"]:
    lines += ["", "### Comparisons: steps to 50% held-out success, seed by seed", "",
              "x reached (m): the arm's / the baseline's held-out x at the same env steps "
              "(the earlier of their last evaluations).", "",
              "| arm | baseline | seed | arm's steps | baseline's steps | ratio | <= 0.5x "
              "| x reached (m), arm / baseline |",
              "|---|---|---:|---:|---:|---:|---|---|"]
    for c in data["comparisons"]:
      lines += _comparison_rows(c)
  lines += ["", "### Per seed: steps to 50% / 80% held-out success, final success (final "
            "return)", "", *_seed_rows(data)]
  lines += _time_rows(data["arms"])
  return "\n".join(lines) + "\n"


CURVE_ROWS = (("curve", 100.0, "held-out success (%)", (-2, 102)),
              ("x_curve", 1.0, "held-out x reached (m)", None))
"""The plot's rows: (arm report key, scale, y label, y limits)."""


def _plot_bands(ax, data: dict, body: str, key: str, scale: float) -> None:
  """Each arm of `body`: the member mean of one band (`_band`) and its min-max shade."""
  for name, r in data["arms"].items():
    band = r.get(key)
    if r.get("body") != body or not band or not band["steps"]:
      continue
    line, = ax.plot(band["steps"], scale * np.array(band["mean"]), "o-", ms=2, label=name)
    ax.fill_between(band["steps"], scale * np.array(band["min"]), scale * np.array(band["max"]),
                    color=line.get_color(), alpha=0.15)


def plot_curves(data: dict, path: str) -> None:
  """Held-out success and x reached against env steps, each arm's member mean with its
  min-max band: a column per body."""
  bodies = list(dict.fromkeys(r["body"] for r in data["arms"].values() if "body" in r))
  cols = max(len(bodies), 1)
  fig, axes = plt.subplots(len(CURVE_ROWS), cols, figsize=(6 * cols, 8.5), squeeze=False)
  for row, (key, scale, label, ylim) in zip(axes, CURVE_ROWS):
    for ax, body in zip(row, bodies):
      _plot_bands(ax, data, body, key, scale)
      ax.set(title=body, xlabel="env steps per member", ylabel=f"{label}: mean, min-max band")
      if ylim:
        ax.set_ylim(*ylim)
      ax.grid(alpha=0.3)
      if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
  if not bodies:
    axes[0][0].text(0.5, 0.5, "no runs yet", ha="center", va="center")
  fig.suptitle(f"{data['study']} ({data['arena']} arena, seeds "
               f"{' '.join(map(str, data['seeds']))})")
  fig.tight_layout()
  fig.savefig(path, dpi=100)
  plt.close(fig)


def write_report(study: Study, tasks: tuple[Task, ...], opts: Options, out: str,
                 merge: tuple[str, ...] = ()) -> dict:
  """Writes table.md (keeping its hand-written sections), table.json and curves.png to `out`;
  returns the report's data (`report_data`, with `merge`)."""
  os.makedirs(out, exist_ok=True)
  data = report_data(study, tasks, opts, merge)
  write_markdown(os.path.join(out, "table.md"), markdown(data))
  with open(os.path.join(out, "table.json"), "w") as f:
    json.dump(data, f, indent=2)
  plot_curves(data, os.path.join(out, "curves.png"))
  return data


def _without(skip_dirs: tuple[str, ...], keep_checkpoint: str | None = None):
  """A tarfile filter dropping `NAME/<arm>/<d>` for d in `skip_dirs`, every checkpoint but
  `keep_checkpoint` (a folder name under checkpoints/), and the run's lock file (it means
  nothing on another machine)."""

  def keep(info: tarfile.TarInfo) -> tarfile.TarInfo | None:
    parts = info.name.split("/")
    if len(parts) > 2 and (parts[2] in skip_dirs or parts[2] == lock.LOCK_FILE):
      return None
    if len(parts) > 3 and parts[2] == CHECKPOINT_DIR and parts[3] != keep_checkpoint:
      return None
    return info

  return keep


def write_archive(path: str, add: Callable[[tarfile.TarFile], None],
                  limit: int = PACK_LIMIT) -> list[str]:
  """Writes a .tgz through `add`; one over `limit` bytes is split into `path.part0`, ...
  (`cat path.part* | tar xz` restores it), replacing the parts of an earlier pack. Returns the
  files written."""
  folder, base = os.path.split(path)
  for old in os.listdir(folder or "."):
    if re.fullmatch(re.escape(base) + r"\.part\d+", old):
      os.remove(os.path.join(folder, old))
  with tarfile.open(path, "w:gz") as tar:
    add(tar)
  if os.path.getsize(path) < limit:
    return [path]
  parts = []
  with open(path, "rb") as f:
    for i, chunk in enumerate(iter(lambda: f.read(limit - 1), b"")):
      parts.append(f"{path}.part{i}")
      with open(parts[-1], "wb") as g:
        g.write(chunk)
  os.remove(path)
  return parts


def _add_runs(tasks: tuple[Task, ...], name: str) -> Callable[[tarfile.TarFile], None]:
  def add(tar: tarfile.TarFile) -> None:
    for t in tasks:
      if os.path.isdir(t.run_dir):
        tar.add(t.run_dir, f"{name}/{t.arm}", filter=_without((CHECKPOINT_DIR, "tensorboard")))
      if os.path.isfile(t.log_path):
        tar.add(t.log_path, f"{name}/{t.arm}.log")
  return add


def _add_resumable(tasks: tuple[Task, ...], name: str) -> Callable[[tarfile.TarFile], None]:
  """Adds each incomplete arm whole with its newest checkpoint (no TensorBoard files), so that
  a later call on a fresh machine resumes it."""
  from hrljax.run import checkpoint

  def add(tar: tarfile.TarFile) -> None:
    for t in tasks:
      newest = checkpoint.latest_update(os.path.join(t.run_dir, CHECKPOINT_DIR))
      tar.add(t.run_dir, f"{name}/{t.arm}", filter=_without(("tensorboard",), str(newest)))
  return add


def _add_transfer_only(tar: tarfile.TarFile, task: Task, name: str) -> int:
  """Adds a complete arm as a transfer-only copy (`hrljax.run.rundir.transfer_only_copy`: its
  newest checkpoint without optimiser states, a third of the size); returns its update."""
  from hrljax.run import rundir

  with tempfile.TemporaryDirectory() as tmp:
    update = rundir.transfer_only_copy(task.run_dir, os.path.join(tmp, task.arm))
    tar.add(os.path.join(tmp, task.arm), f"{name}/{task.arm}")
  return update


def _add_sources(tasks: tuple[Task, ...], name: str,
                 log: Callable[[str], None]) -> Callable[[tarfile.TarFile], None]:
  """Adds each source arm with its newest checkpoint: a complete one or a transfer-only copy as
  a transfer-only copy, an incomplete one whole, to resume."""
  def add(tar: tarfile.TarFile) -> None:
    for t in tasks:
      state = status(t)
      if state in USABLE:
        update = _add_transfer_only(tar, t, name)
        log(f"pack: source {t.arm} ({state}) for transfers only, update {update} without "
            f"its optimiser states")
        continue
      _add_resumable((t,), name)(tar)
  return add


def _add_policies(tasks: tuple[Task, ...], name: str,
                  log: Callable[[str], None]) -> Callable[[tarfile.TarFile], None]:
  """Adds each complete arm as a transfer-only copy: its final policies, to render, evaluate
  or draw elsewhere."""
  def add(tar: tarfile.TarFile) -> None:
    for t in tasks:
      update = _add_transfer_only(tar, t, name)
      log(f"pack: {t.arm} (complete) policies only, update {update}")
  return add


def _has_checkpoint(task: Task) -> bool:
  return os.path.isdir(os.path.join(task.run_dir, CHECKPOINT_DIR))


def _pack_archive(path: str, add: Callable[[tarfile.TarFile], None], files: list[str],
                  what: str, log: Callable[[str], None]) -> None:
  """Writes one archive of `pack` and appends its files to `files`, unless that would make
  them more than `PACK_FILES`: then it is removed, saying so."""
  parts = write_archive(path, add)
  if len(files) + len(parts) > PACK_FILES:
    for p in parts:
      os.remove(p)
    log(f"pack: {what} need {len(parts)} files, more than the {PACK_FILES} a pack holds with "
        f"the others; left out")
  else:
    files += parts


def pack(study: Study, tasks: tuple[Task, ...], report_dir: str, out: str,
         log: Callable[[str], None] = print, policies: bool = False,
         whole: bool = False) -> list[str]:
  """Writes the report files, `NAME-runs.tgz`, `NAME-sources.tgz` (source arms that have a
  checkpoint), `NAME-resume.tgz` (the other arms that are incomplete and have one; with `whole`,
  the complete ones too, so that a later call can run them on with `--steps`) and, with
  `policies`, `NAME-policies.tgz` (the other complete arms, transfer-only copies) to `out`, at
  most `PACK_FILES` files, in that order of precedence; returns them. Archives that would need
  more files are left out, saying so."""
  os.makedirs(out, exist_ok=True)
  files = []
  for name in REPORT_FILES:
    files.append(shutil.copy(os.path.join(report_dir, name), os.path.join(out, name)))
  files += write_archive(os.path.join(out, f"{study.name}-runs.tgz"),
                         _add_runs(tasks, study.name))
  sources = tuple(t for t in tasks if t.arm in study.sources and _has_checkpoint(t))
  if sources:
    _pack_archive(os.path.join(out, f"{study.name}-sources.tgz"),
                  _add_sources(sources, study.name, log), files, "the sources", log)
  resumable = tuple(t for t in tasks if t.arm not in study.sources and _has_checkpoint(t)
                    and (whole or status(t) == INCOMPLETE))
  if resumable:
    _pack_archive(os.path.join(out, f"{study.name}-resume.tgz"),
                  _add_resumable(resumable, study.name), files,
                  "the arms packed whole" if whole else "the incomplete arms", log)
  done = tuple(t for t in tasks if policies and not whole and t.arm not in study.sources
               and _has_checkpoint(t) and status(t) == COMPLETE)
  if done:
    _pack_archive(os.path.join(out, f"{study.name}-policies.tgz"),
                  _add_policies(done, study.name, log), files, "the complete arms' policies",
                  log)
  for f in files:
    log(f"packed {f} ({os.path.getsize(f) / 2**20:.1f} MiB)")
  return files


def _archives(paths: Iterable[str]) -> dict[str, list[str]]:
  """Archive paths grouped with their parts: {'x.tgz': ['x.tgz.part0', 'x.tgz.part1']}, the
  `-runs.tgz` archives (runs without checkpoints) last, so that a run packed also with its
  checkpoint is restored from that archive."""
  groups: dict[str, list[str]] = {}
  for p in sorted(paths, key=lambda s: [int(t) if t.isdigit() else t
                                        for t in re.split(r"(\d+)", s)]):
    groups.setdefault(re.sub(r"\.part\d+$", "", p), []).append(p)
  return dict(sorted(groups.items(), key=lambda kv: kv[0].endswith("-runs.tgz")))


def _newest_checkpoint(updates: Iterable[str]) -> str:
  """' (checkpoint U)' for the largest U among a run's checkpoint folder names `updates`, ''
  where it has none."""
  numbers = [int(u) for u in updates if u.isdigit()]
  return f" (checkpoint {max(numbers)})" if numbers else ""


def _archived_updates(members: Iterable[tarfile.TarInfo]) -> list[str]:
  """The checkpoint folder names among a run's archive members (`NAME/<arm>/...`)."""
  paths = (m.name.split("/") for m in members)
  return [p[3] for p in paths if len(p) > 3 and p[2] == CHECKPOINT_DIR]


def _updates_here(run_dir: str) -> list[str]:
  """The checkpoint folder names of the run at `run_dir`."""
  folder = os.path.join(run_dir, CHECKPOINT_DIR)
  return os.listdir(folder) if os.path.isdir(folder) else []


def unpack(paths: Iterable[str], root: str, log: Callable[[str], None] = print) -> list[str]:
  """Extracts packed archives (or their parts) under `root`, leaving out every run whose
  directory is already there; returns the runs extracted (`NAME/<arm>`).

  The log names each run with its newest checkpoint, the archive's for a run extracted and the
  one under `root` for a run kept, so that an archive older than the runs it restores (or than
  those already there) shows in the call's first lines."""
  restored = []
  for name, parts in _archives(paths).items():
    try:
      blob = b"".join(open(p, "rb").read() for p in parts)
      tar = tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz")
      members = tar.getmembers()
    except (OSError, tarfile.TarError, EOFError) as e:
      raise UserError(f"cannot read the archive {name}: {e}") from e
    by_run: dict[str, list[tarfile.TarInfo]] = {}
    for m in members:
      if "/" in m.name:
        by_run.setdefault("/".join(m.name.split("/")[:2]), []).append(m)
    new = [r for r in sorted(by_run) if not os.path.exists(os.path.join(root, r))]
    kept = [r for r in sorted(by_run) if r not in new]
    with tar:
      tar.extractall(root, members=[m for r in new for m in by_run[r]], filter="data")
    extracted = ", ".join(r + _newest_checkpoint(_archived_updates(by_run[r])) for r in new)
    here = ", ".join(r + _newest_checkpoint(_updates_here(os.path.join(root, r))) for r in kept)
    log(f"unpacked {name}: {extracted or 'nothing new'} into {root}"
        + (f"; kept what was there: {here}" if kept else ""))
    restored += new
  return restored


def backend() -> str:
  """JAX's default backend, asked in a child process so that this one does not take GPU
  memory from the arms' processes ('cpu' when that fails)."""
  if os.environ.get("JAX_PLATFORMS", "").strip() == "cpu":
    return "cpu"
  try:
    done = subprocess.run([sys.executable, "-c", "import jax; print(jax.default_backend())"],
                          capture_output=True, text=True, timeout=300)
  except (OSError, subprocess.TimeoutExpired):
    return "cpu"
  lines = done.stdout.split()
  return lines[-1] if done.returncode == 0 and lines else "cpu"


def parse(argv: list[str]) -> argparse.Namespace:
  p = ArgumentParser(prog="experiments.study", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("name", nargs="?", help="the study (see experiments/studies.py)")
  p.add_argument("--seeds", type=int, nargs="+", default=list(DEFAULT_SEEDS))
  p.add_argument("--budget-s", type=float, default=DEFAULT_BUDGET_S,
                 help="this call's time limit in seconds (0: none)")
  p.add_argument("--arena", choices=ARENA_NAMES, default=None,
                 help="default: short on a CPU, full on a GPU")
  p.add_argument("--root", default="runs/studies")
  p.add_argument("--jobs", type=int, default=None, help="arms at once (default: 1 on a CPU, "
                 "in this process; 4 on a GPU, one process each)")
  p.add_argument("--steps", type=int, default=None,
                 help="env steps per member for every arm (with --only: for those arms; the "
                 "others, their sources among them, keep their own budgets)")
  p.add_argument("--args", default="", help="flags every arm gets, e.g. '--num-envs 1024'")
  p.add_argument("--out", default=None, help="the report's folder (default ROOT/NAME/report)")
  p.add_argument("--pack", default=None, metavar="OUT_DIR")
  p.add_argument("--pack-policies", action="store_true",
                 help="with --pack: also NAME-policies.tgz, every complete arm that is not a "
                      "source as a transfer-only copy, to render or evaluate on another machine")
  p.add_argument("--pack-whole", action="store_true",
                 help="with --pack: every arm that is not a source whole, with its newest "
                      "checkpoint, in NAME-resume.tgz (complete ones too: a later call can run "
                      "them on with --steps); --pack-policies then adds nothing")
  p.add_argument("--unpack", nargs="+", default=[], metavar="TGZ",
                 help="archives of an earlier --pack to restore under ROOT first")
  p.add_argument("--only", default=None, help="run only these arms (comma-separated)")
  p.add_argument("--report-only", action="store_true")
  p.add_argument("--merge", nargs="+", default=[], metavar="ROOT",
                 help="with --report-only: the same study's runs of other seeds under these "
                 "roots join each arm's members in the report")
  p.add_argument("--gpu-memory", type=float, default=GPU_MEMORY,
                 help="share of the GPU's memory the arms' processes split (default 0.9)")
  return p.parse_args(argv)


def resolve(name: str | None, studies: Mapping[str, Study]) -> Study:
  """The study called `name`.

  Raises:
    UserError: naming the studies, when `name` is missing or unknown.
  """
  if name not in studies:
    what = "give a study NAME" if name is None else f"unknown study {name!r}"
    raise UserError(f"{what}; studies: {', '.join(studies)}")
  return studies[name]


def only_arms(study: Study, only: str | None) -> frozenset[str] | None:
  """The arms of `--only` (comma-separated), or None for every arm.

  Raises:
    UserError: naming the study's arms, when one is not among them.
  """
  if only is None:
    return None
  names = [n.strip() for n in only.split(",") if n.strip()]
  unknown = [n for n in names if n not in {a.name for a in study.arms}]
  if unknown:
    raise UserError(f"unknown arm(s) {', '.join(unknown)} of {study.name}; arms: "
                    f"{', '.join(a.name for a in study.arms)}")
  return frozenset(names)


def _selected(tasks: tuple[Task, ...], names: frozenset[str] | None) -> tuple[Task, ...]:
  return tasks if names is None else tuple(t for t in tasks if t.arm in names)


def _check_options(args: argparse.Namespace) -> None:
  """Refuses, creating nothing, bad numbers and folders that cannot be written."""
  if args.steps is not None and args.steps < 1:
    raise UserError(f"--steps must be at least 1, got {args.steps}")
  if not args.budget_s >= 0:
    raise UserError(f"--budget-s must be >= 0 (0: none), got {args.budget_s}")
  if not 0 < args.gpu_memory <= 1:
    raise UserError(f"--gpu-memory must be in (0, 1], got {args.gpu_memory}")
  for path, what in ((args.root, "--root"), (args.out, "--out"), (args.pack, "--pack")):
    if path is not None:
      check_writable_dir(path, what)
  if args.merge and not args.report_only:
    raise UserError("--merge only reports: give --report-only too")
  for flag, on in (("--pack-policies", args.pack_policies), ("--pack-whole", args.pack_whole)):
    if on and args.pack is None:
      raise UserError(f"{flag} adds to a pack: give --pack OUT_DIR too")
  missing = [root for root in args.merge if not os.path.isdir(os.path.join(root, args.name))]
  if missing:
    raise UserError(f"--merge: no {args.name} study under {', '.join(missing)}")


def _check_train_flags(tasks: tuple[Task, ...], gpu: bool) -> None:
  """Parses and validates every train arm's flags as `hrljax.train` will (on the machine
  defaults of `gpu`), so that a bad `--args` is one error before any arm starts."""
  from hrljax import train
  for task in tasks:
    if task.entry != "train":
      continue
    argv = list(task.argv)
    try:
      train.parse_train(argv, gpu).config.validate()
    except (UserError, ValueError) as e:
      raise UserError(f"arm {task.arm}: {e}") from e


def main(argv: list[str], studies: Mapping[str, Study] | None = None) -> int:
  """Runs, reports and packs one study (see the module docstring); 1 when an arm failed."""
  start = time.time()
  if studies is None:
    from experiments.studies import STUDIES as studies
  args = parse(argv)
  study = resolve(args.name, studies)
  known = args.arena is not None and args.jobs is not None
  gpu = None if known else backend() != "cpu"
  jobs = args.jobs if args.jobs is not None else (4 if gpu else 1)
  if jobs < 1:
    raise UserError(f"--jobs must be at least 1, got {jobs}")
  names = only_arms(study, args.only)
  opts = Options(seeds=tuple(args.seeds), arena=args.arena or ("full" if gpu else "short"),
                 root=args.root, steps=args.steps, steps_arms=names,
                 args=tuple(shlex.split(args.args)))
  _check_options(args)
  tasks = plan(study, opts)
  _check_train_flags(tasks, opts.arena == "full" if gpu is None else gpu)
  selected = _selected(tasks, names)
  if args.unpack:
    unpack(args.unpack, opts.root)
  outcome = {}
  if not args.report_only:
    budget = Budget(deadline=start + args.budget_s if args.budget_s > 0 else None)
    launch = in_process if jobs == 1 else subprocesses(jobs, memory=args.gpu_memory)
    outcome = schedule(selected, launch, jobs, budget, known={t.arm: t for t in tasks})
  out = args.out or os.path.join(study_dir(study, opts), "report")
  data = write_report(study, tasks, opts, out, tuple(args.merge))
  print(markdown(data))
  print(f"report: {out}/{{{','.join(REPORT_FILES)}}}")
  if args.pack:
    pack(study, tasks, out, args.pack, policies=args.pack_policies, whole=args.pack_whole)
  return 1 if FAILED in outcome.values() else 0


if __name__ == "__main__":
  sys.exit(cli(main))
