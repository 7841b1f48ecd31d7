#!/usr/bin/env bash
# A probe, not a recipe: does GRPO move the shipped driver at all? 12 grpo-mpc steps from its LoRA adapter (SFT seed 2
# of the 150-step oracle run) on Circle and 4 generated tracks (rxr's recipe tracks), with the answers' budget raised
# to 256 tokens (the profile's 160 cuts its centerline and smooth answers: docs/results/smollm2-grpo-step), bf16
# (faster on this CPU), everything else the smollm2 profile's (4 answers a step, lr 2e-5, KL 0.04), GRPO seed 0. Then
# validation (mixed-100, the same 20 prompts as the oracle runs) and B', through the merged model's f32 GGUF.
# One SFT seed and one GRPO seed: it can say whether the answers move, not whether GRPO helps (that needs the
# 3 x 3 grid). It decides nothing, and nothing is shipped from it. Written before it ran (2026-12-21).
# Usage: bash docs/results/smollm2-oracle-grpo-probe/run.sh [OUT]
set -euo pipefail
OUT=${1:-runs/smollm2-oracle-grpo-probe}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
VAL=${VAL:-runs/smollm2-oracle150/validation_mixed-100.json}
mkdir -p "$OUT"
source "$(dirname "$0")/../smollm2-lib.sh"
[ -s "$VAL" ] || validation_set "$VAL" mixed-100
name=grpo
if [ ! -s "$OUT/$name/merged/config.json" ]; then
  log "grpo-mpc from the shipped driver: 12 steps, circle + family:mixed:4, 256 tokens, bf16, seed 0"
  t $RXR grpo-mpc --model smollm2-135m --adapter robotxr1_cli/drivers/smollm2-135m-driver \
    --track "circle,family:mixed:4" --max-steps 12 --max-completion-length 256 --eval-steps 0 --save-steps 1000 \
    --rag-k 0 --seed 0 --bf16 --merge --out "$OUT/$name" > "$OUT/$name.txt" 2>&1
fi
t $RXR quantize --model "$OUT/$name/merged" --type f32 --output "$OUT/$name.f32.gguf" --force > /dev/null
[ -s "$OUT/$name.val.f32.json" ] || SET=val answers "$name" f32 --track mixed-100 --prompts "$VAL"
[ -s "$OUT/$name.bprime.f32.json" ] || SET=bprime answers "$name" f32 --track grand_tour
rm -f "$OUT/$name.f32.gguf"
log "done"
