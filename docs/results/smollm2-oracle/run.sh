#!/usr/bin/env bash
# SmolLM2-135M-Instruct taught by rxr's simulation-grounded oracle of the oval (rxr's own track, not the Grand Tour)
# in place of the paper's GPT-4o answers. The one change against smollm2-grpo's SFT: --teacher oracle:oval (400 rows,
# 100 generated phrasings a behaviour, B' phrasings held out, with the oracle's short reasoning). Everything else is
# run.sh's: LoRA r16, lr 1e-3, 40 steps of 2 conversations, fp32, rag-k 0.
# Why this teacher: on the validation set the oval's oracle answers score +87.7 % with 0 wall hits, the best teacher
# tried (docs/results/notes-tiny-pipeline.md); the tiny model could not copy its long answers, a pretrained one may.
# The rules, fixed before this ran:
#   recipe: the oracle teacher beats the paper's data if its mean validation improvement over SFT seeds 0, 1, 2 is
#           higher than the paper-data SFT's at 40 steps (-1132.3 +- 1061.3, docs/results/smollm2-sft-epoch);
#   driver: the shipping rule is unchanged: the highest validation improvement with 0 extraction failures over every
#           candidate (so far SFT seed 2 on the paper's data, +39.9 %).
# Validation = the tiny pipeline's 20 generated phrasings on mixed-100 (seed 2000), f32 GGUF, answer grammar, paper
# protocol, as docs/results/smollm2-driver. Caveat: those phrasings come from the same generator as this teacher's
# training phrasings (none equal), so validation is nearer this student's training data than B' is.
# B' (Grand Tour, paper protocol, f32 and Q5_K_M GGUF) runs after every validation, for the report only.
# Usage: bash docs/results/smollm2-oracle/run.sh [OUT]   (SEEDS="0 1 2", STEPS=40)
set -euo pipefail
OUT=${1:-runs/smollm2-oracle}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
SEEDS=${SEEDS:-"0 1 2"}
STEPS=${STEPS:-40}
BATCH=2
TRACK=mixed-100
mkdir -p "$OUT"
source "$(dirname "$0")/../smollm2-lib.sh"
log "data: the oval oracle's answers (datasets/oracle/oval.json), 100 phrasings a behaviour, rag-k 0"
t $RXR generate-sft-dataset --role mpc --teacher oracle:datasets/oracle/oval.json --track oval --rag-k 0 \
  --output "$OUT/sft_oracle_oval.jsonl" > /dev/null
validation_set "$OUT/validation_$TRACK.json" "$TRACK"
for seed in $SEEDS; do
  name="oracle-s$seed"
  [ -s "$OUT/$name.bprime.q5_k_m.json" ] && continue
  if [ ! -s "$OUT/$name/merged/config.json" ]; then
    log "SFT seed $seed on the oval oracle: LoRA r16, lr 1e-3, $STEPS steps of $BATCH conversations, fp32"
    t $RXR sft --model smollm2-135m --dataset "$OUT/sft_oracle_oval.jsonl" --max-steps "$STEPS" --batch-size "$BATCH" \
      --grad-accum 1 --no-bf16 --seed "$seed" --save-steps 1000 --merge --out "$OUT/$name" > "$OUT/$name.txt"
  fi
  t $RXR quantize --model "$OUT/$name/merged" --type f32 --output "$OUT/$name.f32.gguf" --force > /dev/null
  [ -s "$OUT/$name.val.f32.json" ] || SET=val answers "$name" f32 --track "$TRACK" --prompts "$OUT/validation_$TRACK.json"
  [ -s "$OUT/$name.bprime.f32.json" ] || SET=bprime answers "$name" f32 --track grand_tour
  rm -f "$OUT/$name.f32.gguf"
  t $RXR quantize --model "$OUT/$name/merged" --type q5_k_m --output "$OUT/$name.q5_k_m.gguf" --force > /dev/null
  SET=bprime answers "$name" q5_k_m --track grand_tour
  rm -f "$OUT/$name.q5_k_m.gguf"
done
log "done"
