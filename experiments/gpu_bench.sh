#!/usr/bin/env bash
# The GPU benchmark of issue 5, in one command of at most 10 minutes: ball and ant at 4096 envs
# (every part: floor, (a), (b), (c), (d)) and a sweep of ball at 1024 and 16384 envs (with the
# 4096 run, the sweep 1024/4096/16384).
#
# Run from the repo root on the GPU machine, after the wheel prelude (pip install --target
# /tmp/site .whl/*.whl; export PYTHONPATH=/tmp/site), with $OUT set:
#   bash experiments/gpu_bench.sh
# It writes 8 files, the most the device tool brings back: $OUT/bench-<run>.json and .md for
# the runs ball-4096, ant-4096, ball-1024, ball-16384. The log goes to stderr, each line tagged
# with its run; a summary table of all runs ends stdout.
#
# Why four processes at once: the time goes to compiling (7 large XLA compiles per body and
# size, listed below), minutes per process, on the host CPU (16 cores), while the timed calls
# take seconds. The
# four compile in parallel and share one lock file (--timing-lock), held around every part's
# warm-up and timed calls, so no two processes ever time at once. GPU memory is split with
# XLA_PYTHON_CLIENT_MEM_FRACTION (0.9 of the card in all). Each process is stopped after
# BUDGET_S seconds; the JSON and markdown are rewritten after every part, so a stopped run keeps
# what it measured. BENCH_ARGS adds flags to every process (e.g. BENCH_ARGS="--parts a b").
#
# Expected runtime: 4 to 8 minutes, never more than BUDGET_S (555 s) + 15 s. Compiles per
# process: 7 large ones (floor start + floor rollout, reset + (a), (b), Trainer.init + (c)'s
# update, Brax's reset + Brax's epoch) and many tiny ones. On this repo's 2-core CPU box,
# shared (load average 7), one ball process at 64 envs spent ~410 s of its 453 s compiling:
# floor 11 + 24 s, reset 28 s, (a) 30 s, (b) 54 s, Trainer.init 42 s, (c) 84 s, Brax setup
# 47 s, Brax epoch 92 s. Unshared, that is about half. A GPU host core compiles faster, GPU
# compiles add autotuning and PTX assembly, the full arena has 8 walls instead of 3, ant's model
# is larger (~1.3x): so about 3 to 6 minutes of compiling per process, the four in parallel,
# plus the timed calls one process after another (at 4096 envs ~5-15 s for all parts; at 16384
# about four times that) and ~20 s of startup. If the budget cuts a run, its JSON and markdown
# keep the parts it finished; rerun the rest with BENCH_ARGS="--parts c d", say.
set -u -o pipefail
: "${OUT:?set OUT to the folder the results go to}"
PY=${PYTHON:-python3}
BUDGET_S=${BUDGET_S:-555}
LOCK=$(mktemp /tmp/hrljax-bench-lock.XXXXXX)
export PYTHONUNBUFFERED=1
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader >&2 || true

# bench RUN BODY NUM_ENVS MEMORY_FRACTION [FLAG ...]: one benchmark process, all parts (unless
# the flags say otherwise), GPU defaults (full arena, 100 env steps per rollout call, 2 warm-up
# + 5 timed calls).
bench() {
  XLA_PYTHON_CLIENT_MEM_FRACTION=$4 timeout -k 15 "$BUDGET_S" \
    "$PY" -m hrljax.bench --body "$2" --num-envs "$3" --timing-lock "$LOCK" \
    --out "$OUT/bench-$1" "${@:5}" ${BENCH_ARGS:-} 2>&1 >/dev/null | sed -u "s/^/[$1] /" >&2
}

if [ "${1:-}" = populations ]; then
  bench pop-ball ball 2048 0.45 --parts c --populations 1 5 &
  bench pop-ant ant 2048 0.45 --parts c --populations 1 5 &
else
  bench ball-4096 ball 4096 0.2 &
  bench ant-4096 ant 4096 0.2 &
  bench ball-1024 ball 1024 0.15 &
  bench ball-16384 ball 16384 0.35 &
fi
status=0
for job in $(jobs -p); do
  wait "$job" || status=1
done
rm -f "$LOCK"

"$PY" - "$OUT" <<'PY'
import glob, json, os, sys
paths = sorted(glob.glob(os.path.join(sys.argv[1], "bench-*.json")))
if not paths:
  sys.exit("no results were written")
print(f"{'run':<12} {'part':<6} {'envs':>6} {'env steps/s':>13} {'compile s':>10} {'MiB':>8}")
for path in paths:
  run = os.path.basename(path)[len("bench-"):-len(".json")]
  data = json.load(open(path))
  for r in data["results"]:
    if r["env_steps_per_s"] is None:
      print(f"{run:<12} {r['part']:<6} {r['num_envs']:>6} {r['skipped']}")
      continue
    mem = r["memory_bytes"]["total"] / 2**20 if r["memory_bytes"] else float("nan")
    print(f"{run:<12} {r['part']:<6} {r['num_envs']:>6} {r['env_steps_per_s']:>13,.0f} "
          f"{r['compile_s']:>10.1f} {mem:>8.0f}")
  for q in data["ratios"]:
    print(f"{run:<12} {q['name']:<6} {q['num_envs']:>6} {q['value']:>13.2f} >= {q['minimum']:g} "
          f"{'PASS' if q['passed'] else 'MISS'}{'' if q['applies'] else ' (info only)'}")
  for r in data.get("populations", []):
    if r["env_steps_per_s"] is None:
      print(f"{run:<12} P={r['members']:<4} {r['num_envs']:>6} {r['skipped']}")
      continue
    peak = r["peak_bytes_per_member"]
    print(f"{run:<12} P={r['members']:<4} {r['num_envs']:>6} {r['env_steps_per_s']:>13,.0f} "
          f"{r['compile_s']:>10.1f} {r['memory_bytes_per_member'] / 2**20:>8.0f} MiB/member, "
          f"{r['env_steps_per_s_per_member']:,.0f} env steps/s/member, peak "
          f"{'-' if peak is None else f'{peak / 2**20:.0f}'} MiB/member")
  for q in data.get("population_ratios", []):
    name = f"{'sps' if q['metric'] == 'env_steps_per_s' else 'compile'} P={q['members']}/1"
    print(f"{run:<12} {name:<14} {q['num_envs']:>6} {q['value']:>6.2f} "
          f"{'<=' if q['at_most'] else '>='} {q['bound']:g} "
          f"{'PASS' if q['passed'] else 'MISS'}{'' if q['applies'] else ' (info only)'}")
print(data["meta"]["device_kind"], data["meta"]["versions"])
PY
exit $status
