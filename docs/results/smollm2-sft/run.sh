#!/usr/bin/env bash
# SmolLM2-135M-Instruct on the paper's SFT data, measured on B' (the Grand Tour, paper protocol) on 2 CPU cores.
# Every setting is the smollm2 profile's or named here; nothing below was chosen on B'.
# Usage: bash docs/results/smollm2-sft/run.sh [OUT]   (SEEDS and STEPS from the environment; an SFT seed of
# 40 steps is about 30 minutes on 2 cores, its two evaluations a few more)
set -euo pipefail
OUT=${1:-runs/smollm2-sft}
RXR=${RXR:-.venv/bin/rxr}
SEEDS=${SEEDS:-"0 1 2"}
STEPS=${STEPS:-40}
BATCH=${BATCH:-2}
RAGK=${RAGK:-0}  # memories in the SFT and B' prompts (0: none; the paper's 5 double a step's tokens)
mkdir -p "$OUT"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$OUT/log.txt"; }
t() { local s=$SECONDS; "$@"; log "  $(( SECONDS - s )) s: ${*:1:3}"; }
log "data: the paper's 150 GPT-4o answers (upstream), rag-k $RAGK"
t $RXR generate-sft-dataset --role mpc --teacher upstream --rag-k "$RAGK" --output "$OUT/sft_upstream.jsonl" > /dev/null
if [ ! -s "$OUT/untrained.json" ]; then
  log "untrained SmolLM2 on B' (Hugging Face, free text: its extraction failures count)"
  t $RXR eval-control --model smollm2-135m --track grand_tour --max-new-tokens 256 \
    --json "$OUT/untrained.json" --completions "$OUT/untrained.completions.jsonl" > "$OUT/untrained.txt"
fi
for seed in $SEEDS; do
  log "SFT seed $seed: LoRA r16, lr 1e-3, $STEPS steps of $BATCH conversations, bf16 autocast"
  t $RXR sft --model smollm2-135m --dataset "$OUT/sft_upstream.jsonl" --max-steps "$STEPS" --batch-size "$BATCH" \
    --grad-accum 1 --bf16 --seed "$seed" --save-steps 1000 --merge --out "$OUT/sft-s$seed" > "$OUT/sft-s$seed.txt"
  # the model's own answers through llama.cpp (f32 GGUF, answer grammar), then its Q5_K_M
  for qt in f32 q5_k_m; do
    t $RXR quantize --model "$OUT/sft-s$seed/merged" --type $qt --output "$OUT/sft-s$seed.$qt.gguf" --force \
      > "$OUT/sft-s$seed.$qt.quantize.txt"
    t $RXR eval-control --model "$OUT/sft-s$seed.$qt.gguf" --track grand_tour --max-new-tokens 256 --rag-k "$RAGK" \
      --json "$OUT/sft-s$seed.$qt.json" --completions "$OUT/sft-s$seed.$qt.completions.jsonl" > "$OUT/sft-s$seed.$qt.txt"
  done
done
log "done"
