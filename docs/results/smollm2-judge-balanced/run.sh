#!/usr/bin/env bash
# A second decision judge on SmolLM2-135M-Instruct (issue 34): balanced rows, then a calibration stage on the natural
# rows, the two-stage design that took rxr's tiny judge to 89.00 %. The first SmolLM2 judge (docs/results/smollm2-judge,
# natural rows only, 300 steps) read 2 of 8 instructions and answered the six rare-True ones always False: 84.38 % on
# validation, 85.50 % on the test windows, under the bar of 86.82 %. Everything below was fixed before the run:
#   data       the shipped 800 training windows x 8 instructions, 'rules' answers, 2 memories in each prompt (the
#              prompt the judge is evaluated with): 6,400 natural rows; stage 1 repeats each instruction's minority
#              label until True and False are as frequent (robotxr1_cli.datagen.sft.balance_labels: 10,736 rows)
#   stage 1    LoRA r16, lr 1e-3 (the smollm2 profile), 4 conversations a step, 200 steps on the balanced rows, seed 0
#   stage 2    from stage 1's final adapter: lr 2e-4, 100 steps on the natural rows, seed 0 (calibration: the label
#              prior back, as the tiny judge's second stage)
#   precision  bf16 autocast: on this CPU (AMD EPYC, avx512_bf16) it is the faster of the two (see the note below)
#   judging    Q8_0 GGUF through llama.cpp, the answer grammar, greedy, 96 new tokens, 2 workers (as the first judge)
#   candidates stage 1 at steps 100, 200; stage 2 at steps 50, 100. Each is judged on the 48 validation windows
#              driven on mixed-100 (seed 3000, never trained on; the first judge's windows)
#   choice     the highest validation accuracy; a tie goes to the earlier candidate in the order above; the chosen one
#              judges the 200 test windows once, and the test decides nothing
# Stage 1 was first launched with 300 steps; at step 12 (no checkpoint, nothing judged) the steps took about 29 s, so
# it was restarted with 200 to fit the budget: about 2.4 hours of SFT, a validation about 11 minutes, the test about 50.
# Restarted once more at step 6 (again before any checkpoint), once rxr's trainers stopped glibc trimming the freed
# heap (the first version set the trim threshold to 2 GiB, and steps took 40-50 s): glibc's allocator keeps freed
# memory (the env below, and rxr's trainers with RXR_MALLOC=keep; docs/training.md). Its heap grows step after step
# (21.8 GB resident of this machine's 24 after 101 steps, 9.8 GB a minute after a resume), so the run is stopped by
# hand after each checkpoint-100 and started again, which resumes it with a fresh heap (log.txt says when). The run
# spans sessions: run it again and it goes on, each SFT stage from its last checkpoint, every finished evaluation kept.
# A new session on 2026-12-23 found a new machine: runs/ had not survived, and its CPU (AMD EPYC, family 25 model 1, AVX2,
# no avx512_bf16) multiplies bf16 matrices 4.8x slower than fp32 (a 2800x576 by 576x1536 product: 437 against 92 ms).
# So the run started again from step 0, before anything of it was judged, with the precision taken from the CPU:
# bf16 where it has avx512_bf16 or amx_bf16, fp32 elsewhere (log.txt says which). balanced-100's validation from the
# first machine (bf16) is kept in the report as that machine's; this run's candidates are judged afresh. The validation
# track mixed-100 is now generated on first use (generate-decision-dataset did not, and the old machine had it).
# Each stage's candidates are judged on validation as soon as that stage ends (the choice still waits for all four).
# Usage: bash docs/results/smollm2-judge-balanced/run.sh [OUT]     STOP_AFTER=stage1|train|validate
# SEED (default 0) seeds both SFT stages; FROM (default this folder) is where a run takes a committed stage1-adapter/
# and evals/ from (the second seed's run, docs/results/smollm2-judge-seed1/run.sh, names its own folder).
# REASONING (unset: the rules reasoning, as above) is generate-sft-dataset's --reasoning for the rows, and JUDGE_TOKENS
# (default 96) the judging budget (smollm2-judge-compare/run.sh sets both).
set -euo pipefail
OUT=${1:-runs/smollm2-judge-balanced}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
QUANT=q8_0
SEED=${SEED:-0}
HERE=$(dirname "$0")
FROM=${FROM:-$HERE}
export MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1000000000000 RXR_MALLOC=keep  # see below
mkdir -p "$OUT"
# PREC (bf16 or fp32) fixes the precision; unset, it is taken from the CPU
if [ -n "${PREC:-}" ]; then :; elif grep -qwE 'avx512_bf16|amx_bf16' /proc/cpuinfo 2>/dev/null; then PREC=bf16; else PREC=fp32; fi
case $PREC in bf16|fp32) ;; *) echo "PREC must be bf16 or fp32, not '$PREC'" >&2; exit 2;; esac
source "$(dirname "$0")/../smollm2-lib.sh"  # log, t, judge
stage() {  # stage DIR STEPS ROWS LR [--adapter A]: one SFT stage, resumed from its last checkpoint when there is one
  local dir=$1 steps=$2 rows=$3 lr=$4; shift 4
  [ -s "$OUT/$dir/adapter_config.json" ] && return 0
  local resume=""
  ls -d "$OUT/$dir"/checkpoints/checkpoint-* > /dev/null 2>&1 && resume="--resume"
  log "SFT $dir: seed $SEED, $steps steps of 4 conversations on $(basename "$rows"), lr $lr, $PREC ${resume:+(resumed)}"
  t $RXR sft --model smollm2-135m --dataset "$rows" --max-steps "$steps" --batch-size 4 --grad-accum 1 \
    --learning-rate "$lr" "--$([ $PREC = bf16 ] || printf no-)bf16" --seed "$SEED" --save-steps 50 $resume --config "$OUT/sft-config.yaml" "$@" \
    --out "$OUT/$dir" > "$OUT/$dir.txt"
}
if [ ! -s "$OUT/balanced.jsonl" ]; then
  log "data: 800 training windows x 8 instructions, ${REASONING:-rules} answers, rag-k 2; balanced copy; validation on mixed-100"
  t $RXR generate-sft-dataset --role decision --teacher rules ${REASONING:+--reasoning $REASONING} --rag-k 2 \
    --output "$OUT/rows.jsonl" > /dev/null
  $PY - "$OUT" <<'PY'
import json, os, sys
from robotxr1_cli.datagen.sft import balance_labels
out = sys.argv[1]
rows = [json.loads(line) for line in open(f"{out}/rows.jsonl")]
with open(f"{out}/balanced.jsonl.tmp", "w") as f:
    f.writelines(json.dumps(r) + "\n" for r in balance_labels(rows))
os.replace(f"{out}/balanced.jsonl.tmp", f"{out}/balanced.jsonl")
PY
fi
if [ ! -s "$OUT/validation/test.jsonl" ]; then
  t $RXR generate-decision-dataset --out "$OUT/validation" --track mixed-100 --train-per-style 0 --test-per-style 6 \
    --seed 3000 > /dev/null
fi
printf 'keep_checkpoints: 0\n' > "$OUT/sft-config.yaml"  # every checkpoint stays: each candidate is one
# A run that spans sessions on machines that keep nothing: stage 1's final adapter and the finished validations are
# committed beside this script (stage1-adapter/, evals/), and a new machine starts from them.
if [ ! -s "$OUT/balanced/adapter_config.json" ] && [ -s "$FROM/stage1-adapter/adapter_config.json" ]; then
  mkdir -p "$OUT/balanced"; cp "$FROM"/stage1-adapter/* "$OUT/balanced/"
  log "stage 1's final adapter taken from $FROM/stage1-adapter (trained in an earlier session)"
fi
# REUSE (a glob, default every one) names the committed validations a run takes; run-threads1.sh takes stage 1's only
for f in "$FROM"/evals/val-${REUSE:-*}.json "$FROM"/evals/val-${REUSE:-*}.completions.jsonl; do [ -s "$f" ] && [ ! -s "$OUT/$(basename "$f")" ] && cp "$f" "$OUT/"; done
stage balanced 200 "$OUT/balanced.jsonl" 1e-3
CANDIDATES="balanced-100:balanced/checkpoints/checkpoint-100 balanced-200:balanced
calibrated-50:calibrated/checkpoints/checkpoint-50 calibrated-100:calibrated"
validate() {  # validate STAGE: judge that stage's candidates on the validation windows
  for c in $CANDIDATES; do
    case ${c%%:*} in "$1"-*) log "validation: ${c%%:*}"; judge "$OUT/${c#*:}" "val-${c%%:*}" "$OUT/validation/test.jsonl" ;; esac
  done
}
validate balanced
[ "${STOP_AFTER:-}" = stage1 ] && { log "stopped after stage 1 and its validations (STOP_AFTER=stage1)"; exit 0; }
stage calibrated 100 "$OUT/rows.jsonl" 2e-4 --adapter "$OUT/balanced"
[ "${STOP_AFTER:-}" = train ] && exit 0
validate calibrated
[ "${STOP_AFTER:-}" = validate ] && exit 0
best=$($PY - "$OUT" $CANDIDATES <<'PY'
import json, sys
out, names = sys.argv[1], [c.split(":")[0] for c in sys.argv[2:]]
rows = [(json.load(open(f"{out}/val-{n}.json"))["accuracy_pct"], -i, n) for i, n in enumerate(names)]
acc, _, name = max(rows)  # a tie goes to the earlier candidate
json.dump({"rule": "highest validation accuracy, a tie to the earlier candidate", "candidate": name,
           "validation_pct": acc, "validation": {n: a for a, _, n in rows}}, open(f"{out}/choice.json", "w"), indent=1)
print(name)
PY
)
log "chosen on validation: $best; the test windows, once"
for c in $CANDIDATES; do [ "${c%%:*}" = "$best" ] && judge "$OUT/${c#*:}" "test-$best" datasets/decision/test.jsonl; done
log "done"
