#!/usr/bin/env bash
# CPU transfer study on the short arena (what fits a 2-core machine): the embedded default
# ball run, then ball -> damaged-ball with a frozen HL (fresh and finetuned LL), a finetuned
# HL, and damaged-ball trained from scratch, all with the same seed and env-step budget.
# Usage: bash experiments/cpu_transfer.sh [ROOT=runs/cpu]   (about 40 min on 2 cores)
set -euo pipefail
ROOT=${1:-runs/cpu}
STEPS=${STEPS:-600000}
PY=${PY:-.venv/bin/python}
mkdir -p "$ROOT"
run() { echo "== $*"; "$PY" "$@" 2>&1 | tr '\r' '\n' | grep -v '^hrl-\|^flat-' || true; }
run -m hrljax.train --run "$ROOT/ball" --total-steps "$STEPS"
run -m hrljax.transfer --src ball --dst damaged-ball --ckpt "$ROOT/ball" --ll fresh \
    --run "$ROOT/damaged-hl-frozen-ll-fresh" --total-steps "$STEPS"
run -m hrljax.transfer --src ball --dst damaged-ball --ckpt "$ROOT/ball" --ll finetune \
    --run "$ROOT/damaged-hl-frozen-ll-finetune" --total-steps "$STEPS"
run -m hrljax.train --body damaged-ball --run "$ROOT/damaged-scratch" --total-steps "$STEPS"
run -m hrljax.transfer --src ball --dst damaged-ball --ckpt "$ROOT/ball" --hl finetune \
    --ll finetune --run "$ROOT/damaged-hl-finetune-ll-finetune" --total-steps "$STEPS"
"$PY" -m experiments.summarize "$ROOT" results/cpu/transfer-damaged-ball --baseline damaged-scratch
