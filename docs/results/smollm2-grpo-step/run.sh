#!/usr/bin/env bash
# Where a grpo-mpc step's time goes on this CPU, fp32 against bf16 autocast: SmolLM2-135M from the shipped driver's
# LoRA adapter (the answers a GRPO run from it would sample), 4 answers a step of at most 160 tokens (the smollm2
# profile), Circle, no memories, no evaluation during training, seed 0. STEPS steps each (default 4); the first step
# is a warm-up and the summary averages the rest. Run it alone on the machine: the figures are wall-clock.
# Usage: bash docs/results/smollm2-grpo-step/run.sh [OUT]   then   python docs/results/smollm2-grpo-step/summarize.py OUT
set -euo pipefail
OUT=${1:-runs/smollm2-grpo-step}
RXR=${RXR:-.venv/bin/rxr}
STEPS=${STEPS:-4}
ADAPTER=robotxr1_cli/drivers/smollm2-135m-driver
mkdir -p "$OUT"
exec > >(tee -a "$OUT/log.txt")  # the timestamps give the run's wall time (summarize.py)
for prec in fp32 bf16; do
  [ -s "$OUT/$prec/metrics.jsonl" ] && [ "$(wc -l < "$OUT/$prec/metrics.jsonl")" -ge "$STEPS" ] && continue
  flag=--no-bf16; [ $prec = bf16 ] && flag=--bf16
  echo "[$(date -u +%H:%M:%S)] $prec: $STEPS grpo-mpc steps"
  rm -rf "$OUT/$prec"
  $RXR grpo-mpc --model smollm2-135m --adapter "$ADAPTER" --track circle --max-steps "$STEPS" --eval-steps 0 \
    --save-steps 1000 --rag-k 0 --seed 0 $flag --out "$OUT/$prec" > "$OUT/$prec.txt" 2>&1
done
lscpu | grep -E "Model name|^CPU\(s\)|Flags" | sed 's/Flags:.*\(avx512_bf16\).*/Flags: ... \1 .../' | tr -s ' ' > "$OUT/cpu.txt"
echo "[$(date -u +%H:%M:%S)] done"
