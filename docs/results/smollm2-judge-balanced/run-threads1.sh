#!/usr/bin/env bash
# The judge's headline with one thread (issue 34, point 4): run.sh's stage 2 (calibration, 100 steps, seed 0) trained
# again with RXR_THREADS=1, from stage 1's committed adapter (trained with 2 threads), then run.sh's rule unchanged:
# calibrated-50 and calibrated-100 judged on validation, the better one on the 200 test windows once. Stage 1's
# validations are taken from evals/ (balanced-100 35.94 %, balanced-200 53.65 %); stage 1 itself (1.57 hours with 2
# threads) is not trained again, so this measures what one thread changes in stage 2 and after, not in stage 1.
# The judging was 2 workers of 1 thread each in the first run too (eval-decision shares out llama.cpp's threads), so
# only the torch side (training, the LoRA merge) runs with another thread count. calibrated-50 is judged on
# validation as soon as its checkpoint is written, beside the training's steps 51-100 (the second core is idle);
# that changes the steps' seconds, not their numbers.
# Usage: bash docs/results/smollm2-judge-balanced/run-threads1.sh [OUT]
set -euo pipefail
OUT=${1:-runs/smollm2-judge-threads1}
HERE=$(dirname "$0")
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
QUANT=q8_0
# PREC=fp32: the first run's precision (its CPU had no avx512_bf16), whatever this CPU has
export RXR_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 REUSE='balanced-*' PREC=fp32
mkdir -p "$OUT"
source "$HERE/../smollm2-lib.sh"
log "RXR_THREADS=1, $PREC: stage 2 from $HERE/stage1-adapter; CPU family $(grep -m1 -oP 'cpu family\s*: \K\d+' /proc/cpuinfo) model $(grep -m1 -oP '^model\s*: \K\d+' /proc/cpuinfo), avx512_bf16: $(grep -qw avx512_bf16 /proc/cpuinfo && echo yes || echo no)"
STOP_AFTER=train bash "$HERE/run.sh" "$OUT" > "$OUT/train.out" 2>&1 &
train=$!
# While steps 1-50 train on one core: the shipped adapter (the first run's calibrated-50) quantized and judged on
# validation on this machine, to tell what the machine changes in the merge, the GGUF and llama.cpp's answers (the
# first run: GGUF sha256 958ddfec..., 87.24 %) from what training with one thread changes
until [ -e "$OUT/calibrated.txt" ] || ! kill -0 $train 2> /dev/null; do sleep 10; done  # stage 2 has started
if [ -s "$OUT/validation/test.jsonl" ]; then
  log "validation: the shipped judge-adapter, on this machine, beside steps 1-50"
  judge "$HERE/judge-adapter" val-shipped-calibrated-50 "$OUT/validation/test.jsonl"
fi
ck="$OUT/calibrated/checkpoints/checkpoint-50"
until [ -s "$ck/rng_state.pth" ] || ! kill -0 $train 2> /dev/null; do sleep 20; done
if [ -s "$ck/rng_state.pth" ]; then
  sleep 30  # the checkpoint's last files
  log "validation: calibrated-50, beside steps 51-100"
  judge "$ck" val-calibrated-50 "$OUT/validation/test.jsonl"
fi
wait $train
bash "$HERE/run.sh" "$OUT" > "$OUT/rest.out" 2>&1
