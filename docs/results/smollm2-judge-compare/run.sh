#!/usr/bin/env bash
# The SmolLM2 judge with the compare reasoning (issue 34): does a judge whose SFT answers write each number's side of
# its threshold next to it, then whether the rule holds, answer from what it read? The rules judges do not: on the
# 48 validation windows their stated numbers imply the right verdict in 85-95 % of the cases, their answers follow
# those numbers in 48-91 % (docs/results/smollm2-judge-audit). Fixed before any of it ran:
#   the plan   the rules judges' plan unchanged (../smollm2-judge-balanced/run.sh through ../smollm2-judge-seed1/run.sh:
#              the shipped 800 training windows x 8 instructions, 2 memories; stage 1 200 steps on the balanced rows,
#              lr 1e-3; stage 2 100 steps on the natural rows, lr 2e-4; LoRA r16, 4 conversations a step; fp32, torch's
#              default threads; the candidates balanced-100/200, calibrated-50/100 on the same validation windows;
#              the highest validation accuracy chosen, a tie to the earlier; the test windows once), except:
#   reasoning  generate-sft-dataset --reasoning compare (the rows' answers; the prompts are the same bytes)
#   budget     128 new tokens when judging, not 96: compare's longest answer ('Don't move') is 95 tokens of SmolLM2's
#              tokenizer against 88 for rules, and a cut answer is an extraction failure (greedy answers that end
#              before 96 are the same either way)
#   seeds      SEED=0, then 1 and 2 (SEED=N bash run.sh), each its own folder runs/smollm2-judge-compare-sN
#   verdict    compare replaces rules as the recipe only if its seeds' mean validation accuracy of the chosen
#              candidates beats the rules seeds' on the same windows (seed 0 with stage 2 on one thread 86.46, seed 1
#              84.90, seed 2 87.24: their mean 86.20, ../smollm2-judge-seed2); the test is reported, never used to choose
# Usage: [SEED=N] bash docs/results/smollm2-judge-compare/run.sh [OUT]     STOP_AFTER=stage1|train|validate
set -euo pipefail
HERE=$(dirname "$0")
SEED=${SEED:-0}
export REASONING=compare JUDGE_TOKENS=128
SEED=$SEED FROM=$HERE/s$SEED exec bash "$HERE/../smollm2-judge-seed1/run.sh" "${1:-runs/smollm2-judge-compare-s$SEED}"
