#!/usr/bin/env bash
# run.sh again with one thread for torch and llama.cpp (RXR_THREADS=1): another float reduction order, as another
# CPU gives. Two SFT seeds run side by side on 2 cores, then the third; each seed writes its own folder, and
# OUT/all links their evaluations together for summarize.py.
# Usage: bash docs/results/smollm2-grpo/run-threads1.sh [OUT]
set -euo pipefail
OUT=${1:-runs/smollm2-grpo-threads1}
HERE=$(dirname "$0")
export RXR_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
mkdir -p "$OUT/all"
( SEEDS=0 bash "$HERE/run.sh" "$OUT/s0" > "$OUT/s0.out" 2>&1; SEEDS=2 bash "$HERE/run.sh" "$OUT/s2" > "$OUT/s2.out" 2>&1 ) &
( SEEDS=1 bash "$HERE/run.sh" "$OUT/s1" > "$OUT/s1.out" 2>&1 ) &
wait
for s in s0 s1 s2; do
  for f in "$OUT/$s"/*.f32.json "$OUT/$s"/*.f32.completions.jsonl; do ln -sf "$(realpath "$f")" "$OUT/all/"; done
done
sort "$OUT"/s*/log.txt > "$OUT/all/log.txt"
