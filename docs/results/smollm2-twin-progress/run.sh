#!/usr/bin/env bash
# The twin's stall and backward rules, its threshold chosen on validation answers, then B' once.
# Every SmolLM2 answer set already recorded is replayed (`--model replay:FILE`, today's parser, no model loaded) and
# checked on the twin (`--verify`); a rejected answer keeps the default parameters.
#  1. validation: the nine models' answers to the 20 validation phrasings on mixed-100 (smollm2-driver's six
#     candidates and smollm2-sft-epoch's three), checked with the twin's default rules;
#  2. the choice, from those verdicts (sweep.py choose): the stall threshold among 0 (off), 0.25, 0.5 and 1.0 m/s
#     with the highest mean shielded validation improvement over the nine sets, a tie to the lower threshold;
#  3. B' (Grand Tour, paper protocol): every answer set with the chosen threshold, for the report only.
# Usage: bash docs/results/smollm2-twin-progress/run.sh OUT
set -euo pipefail
OUT=${1:?an output folder}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
HERE=$(dirname "$0")
DRV=${DRV:-runs/smollm2-driver}
EPO=${EPO:-runs/smollm2-sft-epoch}
GRP=${GRP:-runs/smollm2-grpo}
mkdir -p "$OUT/val" "$OUT/bprime"
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$OUT/log.txt"; }
replay() {  # replay DIR NAME COMPLETIONS [eval-control options]
  local dir=$1 name=$2 file=$3; shift 3
  [ -s "$dir/$name.json" ] && return 0
  log "$dir/$name"
  $RXR eval-control --model "replay:$file" --verify "$@" --json "$dir/$name.json" > "$dir/$name.txt"
}
VAL="--track mixed-100 --prompts $DRV/validation_mixed-100.json"
for m in sft-s0 sft-s1 sft-s2 grpo-s0-g0 grpo-s1-g0 grpo-s2-g0; do
  replay "$OUT/val" "$m" "$DRV/$m.val.completions.jsonl" $VAL
done
for s in 0 1 2; do
  replay "$OUT/val" "epoch-sft-s$s" "$EPO/sft-s$s.val.f32.completions.jsonl" $VAL
done
$PY "$HERE/sweep.py" choose "$OUT/val" "$OUT/choice.json"
T=$($PY -c "import json, sys; print(json.load(open(sys.argv[1]))['chosen'])" "$OUT/choice.json")
log "chosen min_speed $T m/s"
for m in sft-s0 sft-s1 sft-s2 grpo-s0-g0 grpo-s1-g0 grpo-s2-g0; do
  replay "$OUT/bprime" "$m.f32" "$GRP/$m.f32.completions.jsonl" --track grand_tour --twin-min-speed "$T"
done
for q in f32 q5_k_m hf; do
  replay "$OUT/bprime" "driver.$q" "$DRV/driver.bprime.$q.completions.jsonl" --track grand_tour --twin-min-speed "$T"
done
for s in 0 1 2; do
  for q in f32 q5_k_m; do
    replay "$OUT/bprime" "epoch-sft-s$s.$q" "$EPO/sft-s$s.bprime.$q.completions.jsonl" --track grand_tour \
      --twin-min-speed "$T"
  done
done
log "done"
