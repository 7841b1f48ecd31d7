"""The SmolLM2 judge's run (run.sh): every checkpoint's validation row, the choice, the test row.
Usage: python docs/results/smollm2-judge/summarize.py RUN OUT COMMIT

RUN: run.sh's folder (val-STEP.json, choice.json, test-STEP.json, sft/metrics.jsonl, log.txt). Writes
OUT/smollm2-judge.json (commit, command, headline: rxr results-index), OUT/table.md and the evaluations under OUT/evals.
Where the run has not reached the test windows yet, the table says so and the headline gives validation only.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

PAPER = 86.82  # the done-when's bar for the judge (issue 34)
ORDER = ("stopped", "reversing", "forward", "oscillating", "left_wall", "centerline", "fast", "raceline")


def load(p: Path) -> dict | None:
    return json.loads(p.read_text()) if p.is_file() else None


def test_rows(test: dict, label: str) -> list[str]:
    """The test evaluation's Markdown table (per instruction, then overall), headed with the chosen LABEL."""
    pi = test["per_instruction"]
    lines = ["", f"Test windows, once ({label}, Q8_0): {test['windows']} windows, {test['cases']} cases",
             "", "| instruction | accuracy % | labels True / False | failures |", "|---|---|---|---|"]
    lines += [f"| {pi[k]['instruction']} | {pi[k]['accuracy_pct']:.1f} | {pi[k]['true']}/{pi[k]['false']} | "
              f"{pi[k]['failures']} |" for k in ORDER if k in pi]
    lines.append(f"| **overall** | **{test['accuracy_pct']:.2f}** (always False {test['always_false_baseline_pct']:.2f}; "
                 f"the bar {PAPER}) | | {test['extraction_failures']} |")
    return lines


def main(run: Path, out: Path, commit: str) -> None:
    vals = sorted(((int(m.group(1)), json.loads(p.read_text())) for p in run.glob("val-*.json")
                   if (m := re.fullmatch(r"val-(\d+)\.json", p.name))), key=lambda r: r[0])
    choice = load(run / "choice.json")
    test = load(run / f"test-{choice['step']}.json") if choice else None
    lines = ["| checkpoint (SFT step) | validation % | always False % | extraction failures | seconds |",
             "|---|---|---|---|---|"]
    base = load(run / "val-untrained.json")
    if base:
        lines.append(f"| untrained (a baseline, not a candidate) | {base['accuracy_pct']:.2f} | "
                     f"{base['always_false_baseline_pct']:.2f} | {base['extraction_failures']} | {base['wall_seconds']:.0f} |")
    for step, r in vals:
        mark = " (chosen)" if choice and choice["step"] == step else ""
        lines.append(f"| {step}{mark} | {r['accuracy_pct']:.2f} | {r['always_false_baseline_pct']:.2f} | "
                     f"{r['extraction_failures']} | {r['wall_seconds']:.0f} |")
    if test:
        lines += test_rows(test, f"step {choice['step']}")
        headline = (f"SmolLM2-135M judge (LoRA SFT, Q8_0): test {test['accuracy_pct']:.2f} % on {test['windows']} windows "
                    f"(bar {PAPER}, always False {test['always_false_baseline_pct']:.2f}), step {choice['step']} chosen on "
                    f"validation ({choice['validation_pct']:.2f} %)")
    else:
        lines += ["", "The test windows have not run yet: the run is not finished."]
        headline = ("SmolLM2-135M judge (LoRA SFT, Q8_0), unfinished: validation " +
                    (", ".join(f"step {s} {r['accuracy_pct']:.2f} %" for s, r in vals) or "none yet"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text("\n".join(lines) + "\n")
    evals = out / "evals"
    evals.mkdir(exist_ok=True)
    for p in [*run.glob("val-*.json"), *run.glob("test-*.json"), run / "choice.json", run / "log.txt",
              run / "sft" / "metrics.jsonl"]:
        if p.is_file():
            shutil.copyfile(p, evals / p.name)
    res = {"commit": commit, "command": "bash docs/results/smollm2-judge/run.sh runs/smollm2-judge",
           "headline": headline, "bar_pct": PAPER, "choice": choice,
           "untrained_validation": base and {k: base[k] for k in ("accuracy_pct", "always_false_baseline_pct",
                                                                 "extraction_failures", "windows", "cases")},
           "validation": {str(s): {k: r[k] for k in ("accuracy_pct", "always_false_baseline_pct", "extraction_failures",
                                                    "windows", "cases", "wall_seconds")} for s, r in vals},
           "test": test and {k: test[k] for k in ("accuracy_pct", "always_false_baseline_pct", "extraction_failures",
                                                 "windows", "cases", "wall_seconds", "per_instruction")}}
    tmp = out / "smollm2-judge.json.tmp"
    tmp.write_text(json.dumps(res, indent=1) + "\n")
    tmp.replace(out / "smollm2-judge.json")
    print(headline)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3])
