#!/usr/bin/env bash
# The rest of the 3 x 3 grid with one thread (RXR_THREADS=1): GRPO seeds 1 and 2 from each of the three SFT seeds,
# the 6 SFT+GRPO models that run-threads1.sh (GRPO seed 0 only) left out. Each SFT seed is trained again with one
# thread and measured on B' again, as a check against the published SFT files. Two lanes side by side on 2 cores;
# lane A starts with SFT seed 2, and lane B waits for its B' file before its last model.
# Usage: bash docs/results/smollm2-grpo/run-threads1-grid.sh [OUT]
set -euo pipefail
OUT=${1:-runs/smollm2-grpo-threads1-grid}
HERE=$(dirname "$0")
export RXR_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
mkdir -p "$OUT"
( SEEDS=2 GSEEDS="1" bash "$HERE/run.sh" "$OUT" > "$OUT/a1.out" 2>&1
  SEEDS=0 GSEEDS="1 2" bash "$HERE/run.sh" "$OUT" > "$OUT/a2.out" 2>&1 ) &
( SEEDS=1 GSEEDS="1 2" bash "$HERE/run.sh" "$OUT" > "$OUT/b1.out" 2>&1
  until [ -s "$OUT/sft-s2.f32.json" ]; do sleep 30; done
  SEEDS=2 GSEEDS="2" bash "$HERE/run.sh" "$OUT" > "$OUT/b2.out" 2>&1 ) &
wait
