#!/usr/bin/env bash
# After run-threads1-grid.sh: one folder with the whole 1-thread grid (the first 1-thread run's g0 models, as
# committed at 2410ba6, and the new run's SFT seeds and g1/g2 models), summarized into docs/results/smollm2-grpo-threads1.
# Usage: bash docs/results/smollm2-grpo/assemble-threads1-grid.sh [RUN] [COMMIT]
set -euo pipefail
RUN=${1:-runs/smollm2-grpo-threads1-grid}
COMMIT=${2:-c1528ec}
FIRST=2410ba6  # the last commit whose docs/results/smollm2-grpo-threads1 holds only the first 1-thread run
D=docs/results/smollm2-grpo-threads1
ALL=$RUN-all
rm -rf "$ALL"; mkdir -p "$ALL"
for s in 0 1 2; do
  for ext in json completions.jsonl; do
    git show "$FIRST:$D/evals/grpo-s$s-g0.f32.$ext" > "$ALL/grpo-s$s-g0.f32.$ext"
    git show "$FIRST:$D/evals/sft-s$s.f32.$ext" > "$D/evals/xeon-sft-s$s.f32.$ext"  # the Xeon's SFT, kept aside
  done
done
cp "$RUN"/*.f32.json "$RUN"/*.f32.completions.jsonl "$ALL/"
for d in "$RUN"/grpo-s?-g?; do cp "$d/metrics.jsonl" "$D/evals/$(basename "$d").train-metrics.jsonl"; done
cat <(git show "$FIRST:$D/log.txt") "$RUN/log.txt" > "$ALL/log.txt"
cp "$ALL/log.txt" "$D/log.txt"
.venv/bin/python docs/results/smollm2-grpo/summarize.py "$ALL" "$D" \
  "060178e (SFT and g0 rows, Intel Xeon); $COMMIT (SFT trained again, g1 and g2 rows, AMD EPYC Zen 3)" \
  "bash docs/results/smollm2-grpo/run-threads1.sh; bash docs/results/smollm2-grpo/run-threads1-grid.sh (RXR_THREADS=1)"
