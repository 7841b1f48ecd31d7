"""The balanced-then-calibrated SmolLM2 judge (run.sh): each candidate's validation row, what its answers say per
instruction, the choice, the test row.
Usage: python docs/results/smollm2-judge-balanced/summarize.py RUN OUT COMMIT [COMMAND [LABEL]]

RUN: run.sh's folder (val-NAME.json and .completions.jsonl, choice.json, test-NAME.json, balanced/ and calibrated/
metrics.jsonl, log.txt). Writes OUT/smollm2-judge-balanced.json (commit, command, headline: rxr results-index),
OUT/table.md and the evaluations under OUT/evals. An unfinished run gives what it has, and says so. COMMAND (run.sh's
by default) is the command the JSON names; LABEL, when given, opens the headline (another run of the same recipe).
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

_spec = importlib.util.spec_from_file_location("judge_summary", Path(__file__).parent.parent / "smollm2-judge" /
                                               "summarize.py")
assert _spec and _spec.loader
_first = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_first)
PAPER, ORDER, load, test_rows = _first.PAPER, _first.ORDER, _first.load, _first.test_rows  # the first judge's
FIRST = {"validation_pct": 84.38, "test_pct": 85.50}  # docs/results/smollm2-judge: natural rows only, step 200
CANDIDATES = ("balanced-100", "balanced-200", "calibrated-50", "calibrated-100")  # run.sh's order (ties: earlier)
KEYS = ("accuracy_pct", "always_false_baseline_pct", "extraction_failures", "windows", "cases", "wall_seconds")


def said_true(path: Path) -> dict[str, int]:
    """How often the answers say True, per instruction text, from an evaluation's completions."""
    counts: dict[str, int] = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            r = json.loads(line)
            counts[r["instruction"]] = counts.get(r["instruction"], 0) + (r["answer"] is True)
    return counts


def main(run: Path, out: Path, commit: str, command: str = "", label: str = "") -> None:
    vals = {n: r for n in CANDIDATES if (r := load(run / f"val-{n}.json"))}
    choice = load(run / "choice.json")
    test = load(run / f"test-{choice['candidate']}.json") if choice else None
    lines = ["| candidate | validation % | always False % | extraction failures | seconds |", "|---|---|---|---|---|"]
    for n, r in vals.items():
        mark = " (chosen)" if choice and choice["candidate"] == n else ""
        lines.append(f"| {n}{mark} | {r['accuracy_pct']:.2f} | {r['always_false_baseline_pct']:.2f} | "
                     f"{r['extraction_failures']} | {r['wall_seconds']:.0f} |")
    lines.append(f"| the first judge's choice (natural rows, step 200; another CPU) | {FIRST['validation_pct']:.2f} | | | |")
    if vals:
        names = list(vals)
        first = next(iter(vals.values()))["per_instruction"]
        lines += ["", "What the validation answers say: True n/m is n answers True where m labels are True (of 48).", "",
                  "| instruction | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        trues = {n: said_true(run / f"val-{n}.completions.jsonl") for n in names}
        for k in ORDER:
            text = first[k]["instruction"]
            lines.append(f"| {text} | " + " | ".join(
                f"True {trues[n].get(text, 0)}/{vals[n]['per_instruction'][k]['true']} "
                f"({vals[n]['per_instruction'][k]['accuracy_pct']:.1f} %)" for n in names) + " |")
    if test:
        lines += test_rows(test, choice["candidate"])
        headline = (f"SmolLM2-135M judge (LoRA SFT, balanced then calibrated, Q8_0): test {test['accuracy_pct']:.2f} % on "
                    f"{test['windows']} windows (bar {PAPER}, always False {test['always_false_baseline_pct']:.2f}), "
                    f"{choice['candidate']} chosen on validation ({choice['validation_pct']:.2f} %)")
    else:
        lines += ["", "The test windows have not run yet: the run is not finished."]
        headline = ("SmolLM2-135M judge (LoRA SFT, balanced then calibrated, Q8_0), unfinished: validation " +
                    (", ".join(f"{n} {r['accuracy_pct']:.2f} %" for n, r in vals.items()) or "none yet"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text("\n".join(lines) + "\n")
    evals = out / "evals"
    evals.mkdir(exist_ok=True)
    for p in [*run.glob("val-*.json"), *run.glob("val-*.completions.jsonl"), *run.glob("test-*.json"),
              *run.glob("test-*.completions.jsonl"),
              run / "choice.json", run / "log.txt"]:
        if p.is_file():
            shutil.copyfile(p, evals / p.name)
    for stage in ("balanced", "calibrated"):
        if (run / stage / "metrics.jsonl").is_file():
            shutil.copyfile(run / stage / "metrics.jsonl", evals / f"{stage}-metrics.jsonl")
    if label:
        headline = f"{label}: {headline}"
    command = command or "bash docs/results/smollm2-judge-balanced/run.sh runs/smollm2-judge-balanced"
    res = {"commit": commit, "command": command,
           "headline": headline, "bar_pct": PAPER, "first_judge": FIRST, "choice": choice,
           "validation": {n: {k: r[k] for k in KEYS} for n, r in vals.items()},
           "test": test and {**{k: test[k] for k in KEYS}, "per_instruction": test["per_instruction"]}}
    tmp = out / "smollm2-judge-balanced.json.tmp"
    tmp.write_text(json.dumps(res, indent=1) + "\n")
    tmp.replace(out / "smollm2-judge-balanced.json")
    print(headline)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3], *sys.argv[4:6])
