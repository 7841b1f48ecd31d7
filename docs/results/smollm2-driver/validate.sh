#!/usr/bin/env bash
# Choose the SmolLM2 driver that ships (robotxr1_cli/drivers/) on validation, never on B': every SFT and SFT+GRPO
# model of a smollm2-grpo run (either recipe) answers the tiny pipeline's validation set (20 generated phrasings, 5 per behaviour,
# seed 2000) on its validation track mixed-100 (generated, never trained on), through its f32 GGUF, paper protocol.
# The rule, fixed before any of these ran: the highest validation improvement with 0 extraction failures.
# Usage: bash docs/results/smollm2-driver/validate.sh RUN_FOLDER [OUT]
set -euo pipefail
RUN=${1:?the run folder of docs/results/smollm2-grpo/run.sh}
OUT=${2:-runs/smollm2-driver}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
TRACK=mixed-100
mkdir -p "$OUT"
source "$(dirname "$0")/../smollm2-lib.sh"
validation_set "$OUT/validation_$TRACK.json" "$TRACK"
for folder in "$RUN"/sft-s* "$RUN"/grpo-s* "$RUN"/rxr-s*; do
  [ -d "$folder/merged" ] || continue
  name=$(basename "$folder")
  [ -s "$OUT/$name.val.json" ] && continue
  echo "[$(date -u +%H:%M:%S)] $name"
  $RXR quantize --model "$folder/merged" --type f32 --output "$OUT/$name.f32.gguf" --force > /dev/null
  $RXR eval-control --model "$OUT/$name.f32.gguf" --track "$TRACK" --prompts "$OUT/validation_$TRACK.json" \
    --max-new-tokens 256 --rag-k 0 --json "$OUT/$name.val.json" --completions "$OUT/$name.val.completions.jsonl" \
    > "$OUT/$name.val.txt"
  rm -f "$OUT/$name.f32.gguf"
done
echo "[$(date -u +%H:%M:%S)] done"
