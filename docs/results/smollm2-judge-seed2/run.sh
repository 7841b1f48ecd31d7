#!/usr/bin/env bash
# The SmolLM2 judge's third SFT seed (issue 34: count SFT seeds): seed 1's run (../smollm2-judge-seed1/run.sh, which
# calls the first run's plan, ../smollm2-judge-balanced/run.sh) with SEED=2 and nothing else changed: fp32, torch's
# default threads, the same candidates, validation windows and rule, the test once, stage 1 restarted after its
# checkpoint-100. This folder takes stage1-adapter/ and evals/ once they are committed (FROM).
# Usage: bash docs/results/smollm2-judge-seed2/run.sh [OUT]     STOP_AFTER=stage1|train|validate
set -euo pipefail
HERE=$(dirname "$0")
SEED=2 FROM=$HERE exec bash "$HERE/../smollm2-judge-seed1/run.sh" "${1:-runs/smollm2-judge-seed2}"
