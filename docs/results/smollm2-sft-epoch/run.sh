#!/usr/bin/env bash
# One full epoch of SFT for SmolLM2-135M-Instruct, against the 40 steps of smollm2-grpo (80 of the 150 rows, so each
# seed saw another half of the paper's data). The only change: --max-steps 75 (75 steps x 2 conversations = every row
# once). Everything else is run.sh's: the paper's 150 GPT-4o answers, LoRA r16, lr 1e-3, fp32, rag-k 0.
# The rule, fixed before this ran: the step count whose mean validation improvement over the three SFT seeds is higher
# wins (validation = the tiny pipeline's 20 generated phrasings on mixed-100, as docs/results/smollm2-driver); the
# driver rule stays the same (highest validation improvement with 0 extraction failures, over every candidate).
# B' (Grand Tour, paper protocol, f32 and Q5_K_M GGUF) runs after every validation, for the report only.
# Usage: bash docs/results/smollm2-sft-epoch/run.sh [OUT]   (SEEDS="0 1 2", STEPS=75)
set -euo pipefail
OUT=${1:-runs/smollm2-sft-epoch}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
SEEDS=${SEEDS:-"0 1 2"}
STEPS=${STEPS:-75}
BATCH=2
TRACK=mixed-100
mkdir -p "$OUT"
source "$(dirname "$0")/../smollm2-lib.sh"
log "data: the paper's 150 GPT-4o answers (upstream), rag-k 0; validation set: 5 phrasings a behaviour, seed 2000"
t $RXR generate-sft-dataset --role mpc --teacher upstream --rag-k 0 --output "$OUT/sft_upstream.jsonl" > /dev/null
validation_set "$OUT/validation_$TRACK.json" "$TRACK"
for seed in $SEEDS; do
  name="sft-s$seed"
  [ -s "$OUT/$name.val.f32.json" ] && continue
  log "SFT seed $seed: LoRA r16, lr 1e-3, $STEPS steps of $BATCH conversations, fp32"
  t $RXR sft --model smollm2-135m --dataset "$OUT/sft_upstream.jsonl" --max-steps "$STEPS" --batch-size "$BATCH" \
    --grad-accum 1 --no-bf16 --seed "$seed" --save-steps 1000 --merge --out "$OUT/$name" > "$OUT/$name.txt"
  t $RXR quantize --model "$OUT/$name/merged" --type f32 --output "$OUT/$name.f32.gguf" --force > /dev/null
  SET=val answers "$name" f32 --track "$TRACK" --prompts "$OUT/validation_$TRACK.json"
done
for seed in $SEEDS; do
  name="sft-s$seed"
  [ -s "$OUT/$name.bprime.f32.json" ] || SET=bprime answers "$name" f32 --track grand_tour
done
for seed in $SEEDS; do
  name="sft-s$seed"
  [ -s "$OUT/$name.bprime.q5_k_m.json" ] && continue
  t $RXR quantize --model "$OUT/$name/merged" --type q5_k_m --output "$OUT/$name.q5_k_m.gguf" --force > /dev/null
  SET=bprime answers "$name" q5_k_m --track grand_tour
  rm -f "$OUT/$name.q5_k_m.gguf"
done
log "done"
