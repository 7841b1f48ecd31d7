#!/usr/bin/env bash
# The twin in the loop, as deploy-chat --retry runs it: each answer the twin rejects is asked again with the twin's
# reason, up to 2 times (fixed before this ran), and the first accepted answer is scored; one rejected every time
# keeps the defaults. The models: the shipped driver (SFT seed 2, f32 and Q5_K_M GGUF) and the other two SFT seeds
# of the same recipe (f32), so that the spread over SFT seeds is measured too. Validation (mixed-100, 20 phrasings)
# for the driver first, then B' (Grand Tour, paper protocol). The stall threshold is run.sh's choice.
# Usage: bash docs/results/smollm2-twin-progress/retry.sh OUT [GRPO_RUN]
set -euo pipefail
OUT=${1:?the output folder of run.sh}
GRP=${2:-runs/smollm2-grpo}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
DRV=${DRV:-runs/smollm2-driver}
RETRY=2
T=$($PY -c "import json, sys; print(json.load(open(sys.argv[1]))['chosen'])" "$OUT/choice.json")
mkdir -p "$OUT/retry"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$OUT/log.txt"; }
gguf() {  # gguf MODEL_FOLDER NAME TYPE
  [ -s "$OUT/retry/$2.$3.gguf" ] || $RXR quantize --model "$1" --type "$3" --output "$OUT/retry/$2.$3.gguf" --force > /dev/null
}
ask() {  # ask NAME SET eval-control options...
  local name=$1 set=$2; shift 2
  [ -s "$OUT/retry/$name.$set.json" ] && return 0
  log "retry: $name on $set"
  $RXR eval-control --model "$OUT/retry/$name.gguf" --verify --retry "$RETRY" --twin-min-speed "$T" \
    --max-new-tokens 256 --rag-k 0 "$@" --json "$OUT/retry/$name.$set.json" \
    --completions "$OUT/retry/$name.$set.completions.jsonl" > "$OUT/retry/$name.$set.txt"
}
RXR_HOME=${RXR_HOME:-$HOME/.rxr}
gguf "$RXR_HOME/models/smollm2-135m-driver" driver f32
ask driver.f32 val --track mixed-100 --prompts "$DRV/validation_mixed-100.json"
ask driver.f32 bprime --track grand_tour
gguf "$RXR_HOME/models/smollm2-135m-driver" driver q5_k_m
ask driver.q5_k_m bprime --track grand_tour
for s in 0 1; do
  gguf "$GRP/sft-s$s/merged" "sft-s$s" f32
  ask "sft-s$s.f32" bprime --track grand_tour
done
log "retry: done"
