#!/usr/bin/env bash
# The digital twin's verdicts on answers already given: every B' completions file of a run, replayed without the
# model (`--model replay:FILE`, the same parser) and checked on the twin from the protocol's start (`--verify`).
# A rejected answer keeps the default parameters; asked to reverse, an answer that drives forward is rejected.
# Usage: bash docs/results/smollm2-driver/twin.sh OUT COMPLETIONS.jsonl...
set -euo pipefail
OUT=${1:?an output folder}; shift
RXR=${RXR:-.venv/bin/rxr}
mkdir -p "$OUT"
for f in "$@"; do
  name=$(basename "$f" .completions.jsonl)
  [ -s "$OUT/$name.twin.json" ] && continue
  echo "[$(date -u +%H:%M:%S)] $name"
  $RXR eval-control --model "replay:$f" --track grand_tour --verify --workers 1 --json "$OUT/$name.twin.json" \
    > "$OUT/$name.twin.txt"
done
