#!/usr/bin/env bash
# Where the time of (b) and (c) goes on the GPU: one benchmark process per body (BODIES, default
# "ball ant"), one after another, at NUM_ENVS (4096) envs, PARTS ("b c"), each with --profile.
# They run with XLA's GPU command buffers off (XLA_FLAGS=--xla_gpu_enable_command_buffer=):
# with them on, the trace's kernels carry no HLO op and the table by named scope covered only
# 7-12% of a call (results/bench-h100-2026-12-14.md). Command buffers change the speed, so the
# throughputs of this run are information only; the benchmark runs without this flag.
#
# Run from the repo root on the GPU machine after the wheel prelude, with $OUT set:
#   bash experiments/gpu_profile.sh
# Writes $OUT/profile-<body>.tgz (the bench JSON/markdown and, per part, scopes.txt/.json: the
# device time by scope and the share of the call it covers; traces left out for size) and
# prints the tables. About 2-3 minutes per body (compiles).
set -u -o pipefail
: "${OUT:?set OUT to the folder the results go to}"
PY=${PYTHON:-python3}
export PYTHONUNBUFFERED=1
if command -v nvidia-smi >/dev/null; then
  export XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_enable_command_buffer="
fi
status=0
for body in ${BODIES:-ball ant}; do
  dir=$(mktemp -d)
  "$PY" -m hrljax.bench --body "$body" --num-envs "${NUM_ENVS:-4096}" --parts ${PARTS:-b c} --reps 2 \
    --profile "$dir/profile" --out "$dir/bench-$body" 2>&1 >/dev/null \
    | grep --line-buffered -v '^ *$' | sed -u "s/^/[$body] /" || status=1
  find "$dir" \( -name '*.pb' -o -name '*.json.gz' \) -delete
  tar czf "$OUT/profile-$body${TAG:-}.tgz" -C "$dir" .
  rm -rf "$dir"
done
exit $status
