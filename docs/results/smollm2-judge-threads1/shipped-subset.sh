#!/usr/bin/env bash
# The shipped judge adapter (the first run's calibrated-50) on 25 of the 200 shipped test windows (eval-decision's
# --limit: spread evenly; 200 cases), on this machine, with one worker of one thread: the same GGUF on the same
# windows, so any answer that differs from the first run's test completions comes from llama.cpp on this CPU (or from
# the order the cases run in, which llama.cpp's prompt-prefix reuse makes part of the numerics), not from the windows
# or the training. Run beside run-threads1.sh's stage 2 (it takes the second core).
# Usage: bash docs/results/smollm2-judge-threads1/shipped-subset.sh [OUT]
set -euo pipefail
OUT=${1:-runs/smollm2-judge-threads1}
RXR=${RXR:-.venv/bin/rxr}
QUANT=q8_0
export RXR_THREADS=1 OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
mkdir -p "$OUT"
source "$(dirname "$0")/../smollm2-lib.sh"
name=test25-shipped-calibrated-50
if [ ! -s "$OUT/$name.json" ]; then
  log "the shipped judge-adapter on 25 test windows, 1 worker"
  WORKERS=1 judge docs/results/smollm2-judge-balanced/judge-adapter $name datasets/decision/test.jsonl --limit 25
fi
# The same 25 windows in the reverse order, on this machine again: whether the order of the cases alone (through
# llama.cpp's prompt-prefix reuse) moves an answer
name=test25r-shipped-calibrated-50
[ -s "$OUT/$name.json" ] && exit 0
${PY:-.venv/bin/python} - "$OUT" <<'PY'
import json, sys
out = sys.argv[1]
ids = list(dict.fromkeys(json.loads(l)["window_id"] for l in open(f"{out}/test25-shipped-calibrated-50.completions.jsonl")))
windows = {w["id"]: line for line in open("datasets/decision/test.jsonl") if (w := json.loads(line))["id"] in ids}
open(f"{out}/test25-reversed.jsonl", "w").writelines(windows[i] for i in reversed(ids))
PY
log "the shipped judge-adapter on the same 25 test windows, reversed, 1 worker"
WORKERS=1 judge docs/results/smollm2-judge-balanced/judge-adapter $name "$OUT/test25-reversed.jsonl"
