#!/usr/bin/env bash
# CPU transfer study on the short arena (what fits a 2-core machine): a ball source, then
# ball -> damaged-ball with a frozen HL (fresh and finetuned LL), a finetuned HL (finetuned
# LL), and damaged-ball trained from scratch, all with the same seed and env-step budget.
# Usage: bash experiments/cpu_transfer.sh [ROOT]   (ROOT defaults to runs/cpu)
# Settings (environment variables): SEED (0), SRC_STEPS (STEPS: the source's budget), STEPS
# (600000: every damaged-ball run's budget), NAME (transfer-damaged-ball: the results are
# results/cpu/NAME.{md,json,png}), TRAIN_ARGS ("": more training flags for every run, e.g.
# "--ll-discount-mode block"). Runs already complete under ROOT are skipped by the
# training entry points themselves (a stopped run resumes).
# Recorded: `bash experiments/cpu_transfer.sh` (seed 0, 600k, about 40 min on 2 cores) and
# `SEED=<s> SRC_STEPS=1200000 STEPS=2000000 NAME=transfer-damaged-ball-s<s> bash
# experiments/cpu_transfer.sh runs/cpu-s<s>` (about 35 min per seed).
set -euo pipefail
ROOT=${1:-runs/cpu}
SEED=${SEED:-0}
STEPS=${STEPS:-600000}
SRC_STEPS=${SRC_STEPS:-$STEPS}
NAME=${NAME:-transfer-damaged-ball}
PY=${PY:-.venv/bin/python}
mkdir -p "$ROOT"
run() { echo "== $*"; "$PY" "$@" --seed "$SEED" ${TRAIN_ARGS:-} 2>&1 | tr '\r' '\n' | grep -v '^hrl-\|^flat-' || true; }
transfer() {
  run -m hrljax.transfer --src ball --dst damaged-ball --ckpt "$ROOT/ball" --total-steps "$STEPS" "$@"
}
run -m hrljax.train --run "$ROOT/ball" --total-steps "$SRC_STEPS"
transfer --ll fresh --run "$ROOT/damaged-hl-frozen-ll-fresh"
transfer --ll finetune --run "$ROOT/damaged-hl-frozen-ll-finetune"
run -m hrljax.train --body damaged-ball --run "$ROOT/damaged-scratch" --total-steps "$STEPS"
transfer --hl finetune --ll finetune --run "$ROOT/damaged-hl-finetune-ll-finetune"
"$PY" -m experiments.summarize "$ROOT" "results/cpu/$NAME" --baseline damaged-scratch
