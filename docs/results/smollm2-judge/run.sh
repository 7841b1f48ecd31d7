#!/usr/bin/env bash
# A decision judge on SmolLM2-135M-Instruct (issue 34): LoRA SFT on the rules' answers, a checkpoint every 50 steps,
# each checkpoint judged on 48 validation windows driven on mixed-100 (never trained on); the best one (a tie goes to
# the earlier step) judges the 200 test windows once. Everything below was fixed before the run:
#   data     the shipped 800 training windows x 8 instructions as they come (6,400 rows, labels not balanced),
#            answers in the 'rules' style, 2 memories (hints) in each prompt, the prompt the judge is evaluated with
#   SFT      LoRA r16, lr 1e-3 (the smollm2 profile), 4 conversations a step, 300 steps (1,200 rows), seed 0, fp32
#   judging  Q8_0 GGUF through llama.cpp with the answer grammar, greedy, 96 new tokens, 2 worker processes
#   choice   the highest validation accuracy; a tie goes to the earlier step; the test windows decide nothing
# Not balanced and one stage only: rxr's tiny judge learnt steadily on the natural rows (78.9 -> 85.7 % on validation
# from step 200 to 800), while its balanced stage swung (69.5, 38.3, 69.3, 81.8 %) and needed a calibration stage.
# A step is about 28 s on 2 cores, a validation about 10 minutes, the test about 45: the run spans sessions; run it
# again and it goes on (the SFT from its last checkpoint, every finished evaluation kept).
# Usage: bash docs/results/smollm2-judge/run.sh [OUT]     STOP_AFTER=train|validate: stop after that stage
set -euo pipefail
OUT=${1:-runs/smollm2-judge}
RXR=${RXR:-.venv/bin/rxr}
STEPS=300
EVERY=50
QUANT=q8_0
mkdir -p "$OUT"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$OUT/log.txt"; }
t() { local s=$SECONDS; "$@"; log "  $(( SECONDS - s )) s: ${*:1:3}"; }
judge() {  # judge ADAPTER NAME WINDOWS: NAME.json, the accuracy of the adapter's GGUF on WINDOWS (ADAPTER -: none)
  [ -s "$OUT/$2.json" ] && return 0
  local adapter=()
  [ "$1" != - ] && adapter=(--adapter "$1")
  t $RXR quantize --model smollm2-135m "${adapter[@]}" --type "$QUANT" --output "$OUT/$2.gguf" --no-check --force \
    > "$OUT/$2.quantize.txt"
  t $RXR eval-decision --model "$OUT/$2.gguf" --dataset "$3" --rag-k 2 --max-new-tokens 96 --workers 2 \
    --json "$OUT/$2.json.tmp" --completions "$OUT/$2.completions.jsonl" > "$OUT/$2.txt"
  mv "$OUT/$2.json.tmp" "$OUT/$2.json"
  rm -f "$OUT/$2.gguf"
}
if [ ! -s "$OUT/rows.jsonl" ]; then
  log "data: 800 training windows x 8 instructions, rules answers, rag-k 2; validation windows on mixed-100"
  t $RXR generate-sft-dataset --role decision --teacher rules --rag-k 2 --output "$OUT/rows.jsonl" > /dev/null
  t $RXR generate-decision-dataset --out "$OUT/validation" --track mixed-100 --train-per-style 0 --test-per-style 6 \
    --seed 3000 > /dev/null
fi
if [ ! -s "$OUT/sft/adapter_config.json" ]; then
  resume=""
  ls -d "$OUT"/sft/checkpoints/checkpoint-* > /dev/null 2>&1 && resume="--resume"
  printf 'keep_checkpoints: 0\n' > "$OUT/sft-config.yaml"  # every checkpoint stays: each one is a candidate
  log "SFT: LoRA r16, lr 1e-3, $STEPS steps of 4 conversations, a checkpoint every $EVERY ${resume:+(resumed)}"
  t $RXR sft --model smollm2-135m --dataset "$OUT/rows.jsonl" --max-steps "$STEPS" --batch-size 4 --grad-accum 1 \
    --no-bf16 --seed 0 --save-steps "$EVERY" $resume --config "$OUT/sft-config.yaml" --out "$OUT/sft" > "$OUT/sft.txt"
fi
[ "${STOP_AFTER:-}" = train ] && exit 0
log "validation: the untrained SmolLM2 (a baseline, not a candidate)"
judge - "val-untrained" "$OUT/validation/test.jsonl"
for step in $(seq "$EVERY" "$EVERY" "$STEPS"); do
  ck="$OUT/sft/checkpoints/checkpoint-$step"
  [ "$step" = "$STEPS" ] && ck="$OUT/sft"
  if [ ! -s "$OUT/val-$step.json" ] && [ ! -d "$ck" ]; then
    # the first run kept only the newest 3 checkpoints (the trainer's default): step 100 went before it was judged
    log "validation: step $step skipped, its checkpoint is gone (not a candidate)"
    continue
  fi
  log "validation: step $step"
  judge "$ck" "val-$step" "$OUT/validation/test.jsonl"
done
[ "${STOP_AFTER:-}" = validate ] && exit 0
best=$(python3 - "$OUT" "$EVERY" "$STEPS" <<'PY'
import json, os, sys
out, every, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rows = [(json.load(open(f"{out}/val-{s}.json"))["accuracy_pct"], s) for s in range(every, steps + 1, every)
        if os.path.isfile(f"{out}/val-{s}.json")]
acc, step = max(rows, key=lambda r: (r[0], -r[1]))  # a tie goes to the earlier step
json.dump({"rule": "highest validation accuracy, a tie to the earlier step", "step": step, "validation_pct": acc,
           "validation": {str(s): a for a, s in rows}}, open(f"{out}/choice.json", "w"), indent=1)
print(step)
PY
)
log "chosen on validation: step $best; the test windows, once"
ck="$OUT/sft/checkpoints/checkpoint-$best"
[ "$best" = "$STEPS" ] && ck="$OUT/sft"
judge "$ck" "test-$best" datasets/decision/test.jsonl
log "done"
