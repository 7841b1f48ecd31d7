#!/usr/bin/env bash
# The paper's recipe on SmolLM2-135M-Instruct: SFT on the paper's data, then grpo-mpc on Circle from that adapter,
# both measured on B' (the Grand Tour, paper protocol) through llama.cpp, paired by SFT seed, on 2 CPU cores.
# Every setting is the smollm2 profile's or named here, fixed before the run; nothing below was chosen on B'.
# fp32 throughout: on this CPU (no avx512_bf16) bf16 autocast made an SFT step about 2x and a grpo-mpc step 1.1x slower.
# Usage: bash docs/results/smollm2-grpo/run.sh [OUT]
#   SEEDS: SFT seeds ("0 1 2"); GSEEDS: GRPO seeds per SFT seed ("0"); GSTEPS: grpo-mpc steps
#   RECIPE: paper (GRPO on Circle; models grpo-sK-gJ) or rxr (rxr's recipe: GRPO on Circle and 4 generated mixed
#   tracks, as the tiny pipeline's; models rxr-sK-gJ); both start from the same SFT models
set -euo pipefail
OUT=${1:-runs/smollm2-grpo}
RXR=${RXR:-.venv/bin/rxr}
SEEDS=${SEEDS:-"0 1 2"}
GSEEDS=${GSEEDS:-"0"}
STEPS=${STEPS:-40}
GSTEPS=${GSTEPS:-12}  # the profile has 40; 12 steps (about 16 minutes here) fit three seeds in a session
BATCH=${BATCH:-2}
RECIPE=${RECIPE:-paper}
case "$RECIPE" in
  paper) GTRACK=circle; PREFIX=grpo ;;
  rxr) GTRACK=circle,family:mixed:4; PREFIX=rxr ;;
  *) echo "RECIPE '$RECIPE': use paper or rxr" >&2; exit 2 ;;
esac
RAGK=${RAGK:-0}  # memories in every prompt (0: none; the paper's 5 double a step's tokens)
mkdir -p "$OUT"
source "$(dirname "$0")/../smollm2-lib.sh"
bprime() {  # bprime MODEL_FOLDER NAME: the f32 GGUF's answers to B' (answer grammar), the paper's protocol
  t $RXR quantize --model "$1" --type f32 --output "$OUT/$2.f32.gguf" --force > "$OUT/$2.f32.quantize.txt"
  t $RXR eval-control --model "$OUT/$2.f32.gguf" --track grand_tour --max-new-tokens 256 --rag-k "$RAGK" \
    --json "$OUT/$2.f32.json" --completions "$OUT/$2.f32.completions.jsonl" > "$OUT/$2.f32.txt"
  rm -f "$OUT/$2.f32.gguf"
}
log "data: the paper's 150 GPT-4o answers (upstream), rag-k $RAGK"
t $RXR generate-sft-dataset --role mpc --teacher upstream --rag-k "$RAGK" --output "$OUT/sft_upstream.jsonl" > /dev/null
for seed in $SEEDS; do
  todo=0
  for g in $GSEEDS; do [ -s "$OUT/$PREFIX-s$seed-g$g.f32.json" ] || todo=1; done
  if [ ! -s "$OUT/sft-s$seed/merged/config.json" ] && { [ $todo = 1 ] || [ ! -s "$OUT/sft-s$seed.f32.json" ]; }; then
    # trained again when its folder is gone (another machine, a cleaned run) and a GRPO run still needs it
    log "SFT seed $seed: LoRA r16, lr 1e-3, $STEPS steps of $BATCH conversations, fp32"
    t $RXR sft --model smollm2-135m --dataset "$OUT/sft_upstream.jsonl" --max-steps "$STEPS" --batch-size "$BATCH" \
      --grad-accum 1 --no-bf16 --seed "$seed" --save-steps 1000 --merge --out "$OUT/sft-s$seed" > "$OUT/sft-s$seed.txt"
  fi
  # B' of the SFT model; delete its json to measure a retrained one again (a check that it is the same model)
  [ -s "$OUT/sft-s$seed.f32.json" ] || bprime "$OUT/sft-s$seed/merged" "sft-s$seed"
  for g in $GSEEDS; do
    name="$PREFIX-s$seed-g$g"
    [ -s "$OUT/$name.f32.json" ] && continue
    log "grpo-mpc from SFT seed $seed, GRPO seed $g: $GSTEPS steps on $GTRACK, the smollm2 profile, fp32"
    t $RXR grpo-mpc --model smollm2-135m --adapter "$OUT/sft-s$seed" --max-steps "$GSTEPS" --seed "$g" --no-bf16 \
      --track "$GTRACK" \
      --rag-k "$RAGK" --eval-steps 0 --save-steps 1000 --merge --out "$OUT/$name" > "$OUT/$name.txt"
    bprime "$OUT/$name/merged" "$name"
  done
done
log "done"
