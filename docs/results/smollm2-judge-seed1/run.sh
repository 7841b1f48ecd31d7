#!/usr/bin/env bash
# The SmolLM2 judge's second SFT seed (issue 34: count SFT seeds): smollm2-judge-balanced/run.sh unchanged but for
# SEED=1 (both SFT stages: the data order and the LoRA initialisation), fp32 as the first run (PREC=fp32, whatever this
# CPU has), torch's default threads (both cores). The same candidates, the same validation windows, the same rule;
# the chosen candidate judges the 200 test windows once. Everything was fixed before the run started.
# Stage 1's heap grows step after step (RXR_MALLOC=keep; the first run was stopped by hand after checkpoint-100 and
# resumed with a fresh heap). Here the script does it: once stage 1's checkpoint-100 is written it stops the run and
# starts it again, which resumes from that checkpoint (stage 2 has 100 steps and runs through).
# The run spans sessions: this folder takes stage1-adapter/ and evals/ once they are committed (FROM, see run.sh).
# Usage: bash docs/results/smollm2-judge-seed1/run.sh [OUT]     STOP_AFTER=stage1|train|validate, as run.sh
# SEED and FROM may be set by a later seed's wrapper (smollm2-judge-seed2/run.sh); unset, this is seed 1's run.
set -euo pipefail
HERE=$(dirname "$0")
export SEED=${SEED:-1} PREC=fp32 FROM=${FROM:-$HERE}
OUT=${1:-runs/smollm2-judge-seed$SEED}
mkdir -p "$OUT"
source "$HERE/../smollm2-lib.sh"
log "seed $SEED, $PREC, torch threads ${RXR_THREADS:-all}; CPU family $(grep -m1 -oP 'cpu family\s*: \K\d+' /proc/cpuinfo) model $(grep -m1 -oP '^model\s*: \K\d+' /proc/cpuinfo), avx512_bf16: $(grep -qw avx512_bf16 /proc/cpuinfo && echo yes || echo no)"
ck="$OUT/balanced/checkpoints/checkpoint-100/rng_state.pth" mark="$OUT/balanced.restarted-100"
while :; do
  setsid bash "$HERE/../smollm2-judge-balanced/run.sh" "$OUT" >> "$OUT/run.out" 2>&1 &
  pid=$!
  while kill -0 $pid 2> /dev/null; do
    if [ -s "$ck" ] && [ ! -s "$OUT/balanced/adapter_config.json" ] && [ ! -e "$mark" ]; then
      sleep 30  # the checkpoint's last files
      log "balanced: checkpoint-100 written; the run stopped and started again (a fresh heap)"
      kill -- -$pid 2> /dev/null || true; wait $pid 2> /dev/null || true
      touch "$mark"; continue 2
    fi
    sleep 20
  done
  wait $pid; exit $?
done
