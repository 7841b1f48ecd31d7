#!/usr/bin/env bash
# The reasoning audit of every published SmolLM2 judge (issue 34): `rxr audit-judge` on each run's saved completions,
# on the windows they were judged on: the 48 validation windows of this CPU (mixed-100, seed 3000, sha256 b18bd70b...,
# committed in smollm2-judge-threads1/evals) and the 200 shipped test windows. No model runs; about a second a file.
# Usage: bash docs/results/smollm2-judge-audit/run.sh [OUT]      (writes OUT/evals/*.json and *.txt, OUT/table.md and
# OUT/smollm2-judge-audit.json; OUT defaults to this folder)
set -euo pipefail
HERE=$(dirname "$0")
OUT=${1:-$HERE}
RXR=${RXR:-.venv/bin/rxr}
PY=${PY:-.venv/bin/python}
R=docs/results
VAL=$R/smollm2-judge-threads1/evals/validation-windows.jsonl
TEST=datasets/decision/test.jsonl
[ "$(sha256sum "$VAL" | cut -c1-16)" = b18bd70b9a21ff26 ] || { echo "$VAL is not the validation windows" >&2; exit 1; }
mkdir -p "$OUT/evals"
# NAME COMPLETIONS WINDOWS: one audit
audit() { COLUMNS=120 $RXR audit-judge "$2" --dataset "$3" --json "$OUT/evals/$1.json" > "$OUT/evals/$1.txt"; }
for seed in 1 2; do
  for c in balanced-100 balanced-200 calibrated-50 calibrated-100; do
    f=$R/smollm2-judge-seed$seed/evals/val-$c.completions.jsonl
    [ -s "$f" ] && audit "val-seed$seed-$c" "$f" "$VAL"
  done
done
audit val-seed0-first-calibrated-50 $R/smollm2-judge-threads1/evals/val-shipped-calibrated-50.completions.jsonl "$VAL"
for c in calibrated-50 calibrated-100; do
  audit "val-seed0-threads1-$c" "$R/smollm2-judge-threads1/evals/val-$c.completions.jsonl" "$VAL"
done
audit test-seed0-first $R/smollm2-judge-balanced/evals/test-calibrated-50.completions.jsonl $TEST
audit test-seed0-threads1 $R/smollm2-judge-threads1/evals/test-calibrated-50.completions.jsonl $TEST
audit test-seed1 $R/smollm2-judge-seed1/evals/test-calibrated-50.completions.jsonl $TEST
f=$R/smollm2-judge-seed2/evals/test-calibrated-50.completions.jsonl
if [ -s "$f" ]; then audit test-seed2 "$f" $TEST; else  # seed 2 chose another candidate, or has not run
  for g in $R/smollm2-judge-seed2/evals/test-*.completions.jsonl; do [ -s "$g" ] && audit test-seed2 "$g" $TEST; done
fi
$PY - "$OUT" "$(git rev-parse --short HEAD)" <<'PY'
import json, os, sys
from pathlib import Path
out, commit = Path(sys.argv[1]), sys.argv[2]
runs = {p.stem: json.loads(p.read_text()) for p in sorted((out / "evals").glob("*.json"))}
cols = ("numbers_right_pct", "implied_right_pct", "follows_pct", "answer_right_pct")
lines = ["| completions | cases | numbers ok % | implied ok % | follows % | right % |", "|---|---|---|---|---|---|"]
for name, r in runs.items():
    o = r["overall"]
    lines.append(f"| {name} | {o['cases']} | " + " | ".join(f"{o[c]:.1f}" for c in cols) + " |")
lines += ["", "Per instruction on the test windows (implied ok / follows / right, %):", "",
          "| instruction | " + " | ".join(n for n in runs if n.startswith("test-")) + " |",
          "|---|" + "---|" * sum(n.startswith("test-") for n in runs)]
keys = next(iter(runs.values()))["per_instruction"]
for k in keys:
    cells = [runs[n]["per_instruction"][k] for n in runs if n.startswith("test-")]
    lines.append(f"| {cells[0]['instruction']} | " + " | ".join(
        f"{c['implied_right_pct']:.1f} / {c['follows_pct']:.1f} / {c['answer_right_pct']:.1f}" for c in cells) + " |")
(out / "table.md").write_text("\n".join(lines) + "\n")
tests = {n: r["overall"] for n, r in runs.items() if n.startswith("test-")}
head = "; ".join(f"{n[5:]}: implied {o['implied_right_pct']:.1f} %, follows {o['follows_pct']:.1f} %, "
                 f"right {o['answer_right_pct']:.1f} %" for n, o in tests.items())
summary = {"commit": commit, "command": "bash docs/results/smollm2-judge-audit/run.sh",
           "headline": "SmolLM2 judges' reasoning audit, test: " + head,
           "overall": {n: r["overall"] for n, r in runs.items()}}
tmp = out / "smollm2-judge-audit.json.tmp"
tmp.write_text(json.dumps(summary, indent=1) + "\n")
os.replace(tmp, out / "smollm2-judge-audit.json")
print((out / "table.md").read_text())
PY
