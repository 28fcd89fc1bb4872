#!/usr/bin/env bash
# The GPU transfer study of issue 4, in stages that each fit one 10-minute command:
#   ball  train the ball source, then (5 processes at once) damaged-ball from scratch and
#         ball -> damaged-ball with frozen HL + fresh LL, frozen HL + finetuned LL, finetuned
#         HL + finetuned LL, finetuned HL + fresh LL
#   ant   ant from scratch (also the source of `legs`) and ball -> ant with frozen and with
#         finetuned HL (needs the ball stage's source)
#   sources  the two sources alone, at once: the ball source and ant from scratch (the legs
#         stage's source), each packed with its newest checkpoint; what a fresh checkout needs
#         before any transfer (run directories under runs/ are not committed)
#   frozen  the ball source, then (3 processes at once) damaged-ball from scratch and the two
#         frozen-HL + fresh-LL transfers, ball -> damaged-ball and ball -> ant: the study's
#         head-to-head runs in one call (ant from scratch is the ant stage's, not rerun)
#   legs  ant-1leg (LEGS="3legs 2legs 1leg" for all) from scratch and ant -> ant-<n> with a
#         frozen HL (needs the ant stage's scratch run as source)
# Every run of a destination uses the same seed and the same env-step budget as its scratch
# run. Settings (environment variables): SEED (0), BALL_STEPS (12M: the ball source's budget),
# DAMAGED_STEPS (BALL_STEPS: every damaged-ball run's), ANT_STEPS (60M), ANT_EVAL_EVERY
# (EVAL_EVERY: updates between evaluations of the frozen stage's ball -> ant run),
# LEGS_STEPS (ANT_STEPS: the budget of every legs-stage run), LEGS ("1leg"), LEGS_ARGS ("":
# more training flags for every run of the legs stage, e.g. "--num-envs 4096"), ANT_TRANSFER
# (1: the ant stage also runs ball -> ant; 0: ant from scratch only), ANT_HL_FINETUNE (1: also
# ball -> ant with a finetuned HL; 0 leaves it out), EVAL_EVERY (10 updates), CKPT_EVERY (25),
# CALL_BUDGET_S (560), ROOT (runs/gpu-transfer), SOURCES (results/gpu/sources: committed
# source-<body>.tgz files, unpacked under ROOT where ROOT lacks the run), MEM (0.15 of the
# GPU's memory per process),
# TRAIN_ARGS ("": more training flags for every run of every stage, e.g. "--ll-discount-mode
# block"; give such runs their own ROOT and SOURCES=none so they don't mix with the default's),
# TAG ("": appended to the tarballs' names, so that several invocations in one call, e.g. one
# per seed and ROOT, do not overwrite each other's).
# Recorded (results/gpu/transfer-*): `ball`; then `ANT_HL_FINETUNE=0 ANT_STEPS=70000000
# CALL_BUDGET_S=555 ... ball ant` (which finished the three ball-stage runs the first call's
# budget had stopped, then ran the ant stage until the budget stopped it); then `ANT_TRANSFER=0
# ANT_STEPS=72000000 LEGS_STEPS=30000000 LEGS=1leg LEGS_ARGS="--num-envs 4096" MEM=0.45
# EVAL_EVERY=25 CALL_BUDGET_S=575 ... ant legs` (the ant source to 72M, then ant-1leg from it);
# block mode: `ROOT=runs/gpu-block SOURCES=none TRAIN_ARGS="--ll-discount-mode block"
# BALL_STEPS=32000000 DAMAGED_STEPS=12000000 ANT_STEPS=51200000 EVAL_EVERY=10 ANT_EVAL_EVERY=25
# MEM=0.3 CALL_BUDGET_S=360 TAG=-block ... frozen` (only the source fitted the budget; it is
# committed as results/gpu/sources-block/source-ball.tgz: rerun with
# SOURCES=results/gpu/sources-block and the stage goes straight to the three transfers).
# Run from the repo root on the GPU machine after the wheel prelude, with $OUT set:
#   bash experiments/gpu_transfer.sh ball [ant] [legs]
# Results: $OUT/transfer-<stage>.tgz holds every run directory of ROOT without checkpoints and
# TensorBoard files (config, metrics.jsonl, summary.json, learning curve); the ball and ant
# stages also write $OUT/source-<body>.tgz, the source run with its newest checkpoint only, so a
# later call on a fresh machine can transfer from it (unpack it under ROOT, carry ROOT).
# Runs already complete under ROOT are skipped; a run stopped by the time budget resumes.
# Summarise here afterwards with experiments/summarize.py, one destination folder at a time.
#
# Processes that run at once share the GPU (XLA_PYTHON_CLIENT_MEM_FRACTION each) and time-slice
# it, so their steps/s are not speed measurements (the benchmark is); their curves against env
# steps are what this study records. Every process gets --time-budget-s so that all of them stop,
# evaluated and checkpointed, before CALL_BUDGET_S (default 560 s) from the start.
set -u -o pipefail
: "${OUT:?set OUT to the folder the results go to}"
PY=${PYTHON:-python3}
ROOT=${ROOT:-runs/gpu-transfer}
SEED=${SEED:-0}
BALL_STEPS=${BALL_STEPS:-12000000}
DAMAGED_STEPS=${DAMAGED_STEPS:-$BALL_STEPS}
ANT_STEPS=${ANT_STEPS:-60000000}
LEGS=${LEGS:-1leg}
LEGS_STEPS=${LEGS_STEPS:-$ANT_STEPS}
DEADLINE=$(( $(date +%s) + ${CALL_BUDGET_S:-560} ))
EVAL_EVERY=${EVAL_EVERY:-10}
COMMON=(--seed "$SEED" --eval-every "$EVAL_EVERY" --checkpoint-every "${CKPT_EVERY:-25}")
read -r -a TRAIN_EXTRA <<< "${TRAIN_ARGS:-}"
COMMON+=(${TRAIN_EXTRA[@]+"${TRAIN_EXTRA[@]}"})
export PYTHONUNBUFFERED=1
mkdir -p "$OUT" "$ROOT"

done_run() {
  "$PY" -c 'import json,sys; sys.exit(0 if json.load(open(sys.argv[1])).get("complete") else 1)' \
    "$ROOT/$1/summary.json" 2>/dev/null
}

# go MODULE NAME FLAGS...: one training process for run ROOT/NAME, its log tagged with NAME
# (progress bars dropped), skipped when the run is complete.
go() {
  local module=$1 name=$2
  shift 2
  if done_run "$name"; then echo "[$name] complete, skipped"; return 0; fi
  local budget=$(( DEADLINE - $(date +%s) - 30 ))
  if (( budget < 60 )); then echo "[$name] not started: ${budget} s left"; return 0; fi
  mkdir -p "$(dirname "$ROOT/$name")"
  XLA_PYTHON_CLIENT_MEM_FRACTION=${MEM:-0.15} "$PY" -m "$module" --run "$ROOT/$name" \
    --time-budget-s "$budget" "${COMMON[@]}" "$@" 2>&1 \
    | tr '\r' '\n' | grep --line-buffered -v '%|\|^ *$' | sed -u "s|^|[$name] |"
}

# pack STAGE DIR...: the runs of DIRs without checkpoints into $OUT/transfer-STAGE.tgz (DIRs
# whose runs never started, e.g. for want of budget, are left out).
pack() {
  local stage=$1 dir dirs=()
  shift
  for dir in "$@"; do [[ -d $ROOT/$dir ]] && dirs+=("$dir"); done
  (( ${#dirs[@]} )) || return 0
  tar czf "$OUT/transfer-$stage${TAG:-}.tgz" --exclude=checkpoints --exclude=tensorboard -C "$ROOT" "${dirs[@]}"
}

# pack_source BODY NAME: run ROOT/NAME with its newest checkpoint only, into source-BODY.tgz.
pack_source() {
  local run="$ROOT/$2" tmp newest
  [[ -d $run/checkpoints ]] || return 0
  newest=$(ls "$run/checkpoints" | sort -n | tail -1)
  tmp=$(mktemp -d)
  mkdir -p "$tmp/$2/checkpoints"
  find "$run" -maxdepth 1 -type f -exec cp {} "$tmp/$2/" \;
  cp -r "$run/checkpoints/$newest" "$tmp/$2/checkpoints/"
  tar czf "$OUT/source-$1${TAG:-}.tgz" -C "$tmp" "$2"
  rm -rf "$tmp"
}

# The two sources, trained the same whichever stage runs them.
ball_source() { go hrljax.train sources/ball --body ball --total-steps "$BALL_STEPS"; }
ant_scratch() { go hrljax.train ant/scratch --body ant --total-steps "$ANT_STEPS"; }
# The damaged-ball runs, the same in the ball and frozen stages: from scratch, and
# damaged_transfer NAME FLAGS... from the ball source.
damaged_scratch() {
  go hrljax.train damaged-ball/scratch --body damaged-ball --total-steps "$DAMAGED_STEPS"
}
damaged_transfer() {
  local name=$1
  shift
  go hrljax.transfer "damaged-ball/$name" --src ball --dst damaged-ball --ckpt "$ROOT/sources/ball" \
    --total-steps "$DAMAGED_STEPS" "$@"
}

stage_ball() {
  ball_source
  damaged_scratch &
  damaged_transfer hl-frozen-ll-fresh --ll fresh &
  damaged_transfer hl-frozen-ll-finetune --ll finetune &
  damaged_transfer hl-finetune-ll-finetune --hl finetune --ll finetune &
  damaged_transfer hl-finetune-ll-fresh --hl finetune --ll fresh &
  wait
  pack ball sources/ball damaged-ball
  pack_source ball sources/ball
}

stage_ant() {
  local src=(--src ball --dst ant --ckpt "$ROOT/sources/ball")
  ant_scratch &
  if [[ ${ANT_TRANSFER:-1} == 1 ]]; then
    go hrljax.transfer ant/from-ball-hl-frozen "${src[@]}" --total-steps "$ANT_STEPS" &
    [[ ${ANT_HL_FINETUNE:-1} == 1 ]] && go hrljax.transfer ant/from-ball-hl-finetune \
      "${src[@]}" --hl finetune --total-steps "$ANT_STEPS" &
  fi
  wait
  pack ant ant
  pack_source ant ant/scratch
}

stage_sources() {
  ball_source &
  ant_scratch &
  wait
  pack sources sources/ball ant/scratch
  pack_source ball sources/ball
  pack_source ant ant/scratch
}

stage_frozen() {
  ball_source
  damaged_scratch &
  damaged_transfer hl-frozen-ll-fresh --ll fresh &
  go hrljax.transfer ant/from-ball-hl-frozen --src ball --dst ant --ckpt "$ROOT/sources/ball" \
    --total-steps "$ANT_STEPS" --eval-every "${ANT_EVAL_EVERY:-$EVAL_EVERY}" &
  wait
  pack frozen sources/ball damaged-ball ant
  pack_source ball sources/ball
}

stage_legs() {
  local n dirs=()
  for n in $LEGS; do
    go hrljax.train "ant-$n/scratch" --body "ant-$n" --total-steps "$LEGS_STEPS" ${LEGS_ARGS:-} &
    go hrljax.transfer "ant-$n/from-ant-hl-frozen" --src ant --dst "ant-$n" \
      --ckpt "$ROOT/ant/scratch" --total-steps "$LEGS_STEPS" ${LEGS_ARGS:-} &
    dirs+=("ant-$n")
  done
  wait
  pack legs "${dirs[@]}"
}

nvidia-smi --query-gpu=name --format=csv,noheader || true
# Committed sources (source-<body>.tgz files of an earlier call, kept in SOURCES) are unpacked
# under ROOT where ROOT lacks that run, so a fresh checkout can transfer without carrying runs/.
for tgz in "${SOURCES:-results/gpu/sources}"/source-*.tgz; do
  [[ -f $tgz ]] || continue
  run=$(tar tzf "$tgz" | head -1 | cut -d/ -f1-2)
  if [[ ! -d $ROOT/$run ]]; then echo "unpacking $tgz into $ROOT/$run"; tar xzf "$tgz" -C "$ROOT"; fi
done
for stage in "$@"; do
  case $stage in
    ball) stage_ball ;;
    ant) stage_ant ;;
    legs) stage_legs ;;
    sources) stage_sources ;;
    frozen) stage_frozen ;;
    *) echo "unknown stage $stage (ball, ant, sources, frozen, legs)" >&2; exit 2 ;;
  esac
done
"$PY" - "$ROOT" <<'PY'
import glob, json, os, sys
for path in sorted(glob.glob(os.path.join(sys.argv[1], "**", "summary.json"), recursive=True)):
  s = json.load(open(path))
  e = s.get("final_eval", {})
  print(f"{os.path.relpath(os.path.dirname(path), sys.argv[1]):<36} {s['env_steps']:>11,} "
        f"complete={s['complete']} success={e.get('success', float('nan')):.3f} "
        f"return={e.get('return', float('nan')):.1f} {s['wall_seconds']:.0f} s")
PY
