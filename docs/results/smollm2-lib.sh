# Shell helpers shared by the SmolLM2 result scripts (source it after setting OUT, RXR and PY).
# log MSG: a timestamped line on stdout and in $OUT/log.txt
log() { echo "[$(date -u +%H:%M:%S)] $*" | tee -a "$OUT/log.txt"; }
# t CMD...: run CMD and log its seconds (summarize.py sums these lines)
t() { local s=$SECONDS; "$@"; log "  $(( SECONDS - s )) s: ${*:1:3}"; }
# answers NAME QUANT TRACK-ARGS...: $OUT/NAME.QUANT.gguf's answers (answer grammar, 256 tokens, no memories),
# written as $OUT/NAME.$SET.QUANT.{json,completions.jsonl,txt}
answers() {
  local name=$1 quant=$2; shift 2
  t $RXR eval-control --model "$OUT/$name.$quant.gguf" --max-new-tokens 256 --rag-k 0 "$@" \
    --json "$OUT/$name.$SET.$quant.json" --completions "$OUT/$name.$SET.$quant.completions.jsonl" \
    > "$OUT/$name.$SET.$quant.txt"
}
# validation_set FILE TRACK: the tiny pipeline's validation set (5 generated phrasings a behaviour, its seed) on TRACK
validation_set() {
  $PY -c "import sys; from pathlib import Path; from robotxr1_cli.recipes.pipeline import check_set, VALIDATION_SEED
check_set(Path(sys.argv[1]), 5, sys.argv[2], seed=VALIDATION_SEED)" "$1" "$2"
}
# judge ADAPTER NAME WINDOWS [EVAL-ARGS...]: $OUT/NAME.json, the decision accuracy of the adapter's $QUANT GGUF on
# WINDOWS (answer grammar, $JUDGE_TOKENS new tokens, default 96, 2 memories, $WORKERS workers, default 2; EVAL-ARGS go to eval-decision, e.g.
# --limit 25); kept when it exists, the GGUF removed after (its sha256 kept in $OUT/NAME.gguf.sha256, so that GGUFs
# made on different machines can be compared)
judge() {
  [ -s "$OUT/$2.json" ] && return 0
  local adapter=$1 name=$2 windows=$3; shift 3
  t $RXR quantize --model smollm2-135m --adapter "$adapter" --type "$QUANT" --output "$OUT/$name.gguf" --no-check \
    --force > "$OUT/$name.quantize.txt"
  (cd "$OUT" && sha256sum "$name.gguf" > "$name.gguf.sha256")
  t $RXR eval-decision --model "$OUT/$name.gguf" --dataset "$windows" --rag-k 2 --max-new-tokens "${JUDGE_TOKENS:-96}" \
    --workers "${WORKERS:-2}" "$@" --json "$OUT/$name.json.tmp" --completions "$OUT/$name.completions.jsonl" \
    > "$OUT/$name.txt"
  mv "$OUT/$name.json.tmp" "$OUT/$name.json"
  rm -f "$OUT/$name.gguf"
}
