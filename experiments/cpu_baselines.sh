#!/usr/bin/env bash
# CPU baseline study on the short arena (the paper's figures 3 and 4 left, at what fits a
# 2-core machine): the HRL agent against the flat, flat-minimap and hrl-noguide baselines on
# the ball, then a flat ball run finetuned on the damaged ball against the flat agent trained
# on the damaged ball from scratch. Same seed for all; the ball runs share one env-step budget,
# the damaged-ball runs another.
# Usage: bash experiments/cpu_baselines.sh [ROOT]   (ROOT defaults to runs/cpu-baselines)
# Settings (environment variables): SEED (0), STEPS (1200000: each ball run), DAMAGED_STEPS
# (2000000: each damaged-ball run), NAME (baselines: the results are
# results/cpu/NAME-ball.{md,json,png} and results/cpu/NAME-damaged-ball.{md,json,png}).
# A complete run under ROOT is not trained again, so an HRL ball run of the same seed and
# budget (e.g. cpu_transfer.sh's source) can be copied to ROOT/ball/hrl beforehand.
# Recorded: `SEED=2 NAME=baselines-s2 bash experiments/cpu_baselines.sh runs/cpu-baselines-s2`
# with runs/cpu-s2/ball copied to runs/cpu-baselines-s2/ball/hrl (about 30 min).
set -euo pipefail
ROOT=${1:-runs/cpu-baselines}
SEED=${SEED:-0}
STEPS=${STEPS:-1200000}
DAMAGED_STEPS=${DAMAGED_STEPS:-2000000}
NAME=${NAME:-baselines}
PY=${PY:-.venv/bin/python}
mkdir -p "$ROOT/ball" "$ROOT/damaged-ball"
run() { echo "== $*"; "$PY" "$@" --seed "$SEED" 2>&1 | tr '\r' '\n' | grep -v '^hrl-\|^flat-' || true; }
for agent in hrl flat flat-minimap hrl-noguide; do
  run -m hrljax.train --agent "$agent" --run "$ROOT/ball/$agent" --total-steps "$STEPS"
done
run -m hrljax.transfer --agent flat --src ball --dst damaged-ball --ckpt "$ROOT/ball/flat" \
    --run "$ROOT/damaged-ball/flat-finetune" --total-steps "$DAMAGED_STEPS"
run -m hrljax.train --agent flat --body damaged-ball --run "$ROOT/damaged-ball/flat-scratch" \
    --total-steps "$DAMAGED_STEPS"
"$PY" -m experiments.summarize "$ROOT/ball" "results/cpu/$NAME-ball" --baseline flat
"$PY" -m experiments.summarize "$ROOT/damaged-ball" "results/cpu/$NAME-damaged-ball" \
    --baseline flat-scratch
