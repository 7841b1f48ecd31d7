#!/usr/bin/env bash
# The second oracle run (STEPS=150 PREC=bf16 run.sh) again with one thread for torch and llama.cpp (RXR_THREADS=1):
# another float reduction order, as another CPU gives. The three SFT seeds run side by side on the 2 cores, each in
# its own folder; OUT/all links their evaluations together for summarize.py.
# What it is for, fixed before it ran (2026-12-21): it decides nothing. It measures how far one thread instead of two
# moves every figure of steps150/report.md (validation, B' f32 and Q5_K_M, answers that differ, loss differences),
# and whether the shipped recipe's seed 2 still meets the issue's driver bar with one thread: B' f32 >= +41.5 %,
# 0 wall hits, 0 extraction failures, Q5_K_M within 5 points, every reverse prompt reversing.
# Usage: bash docs/results/smollm2-oracle/run-threads1.sh [OUT]
set -euo pipefail
OUT=${1:-runs/smollm2-oracle150-threads1}
HERE=$(dirname "$0")
export RXR_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 STEPS=150 PREC=bf16
mkdir -p "$OUT/all"
for s in 0 1 2; do
  ( SEEDS=$s bash "$HERE/run.sh" "$OUT/s$s" > "$OUT/s$s.out" 2>&1 ) &
done
wait
for s in 0 1 2; do
  for f in "$OUT/s$s"/oracle-s*.json "$OUT/s$s"/oracle-s*.completions.jsonl "$OUT/s$s"/oracle-s*.txt; do
    ln -sf "$(realpath "$f")" "$OUT/all/"
  done
  ln -sfn "$(realpath "$OUT/s$s/oracle-s$s")" "$OUT/all/oracle-s$s"
done
sort "$OUT"/s*/log.txt > "$OUT/all/log.txt"
