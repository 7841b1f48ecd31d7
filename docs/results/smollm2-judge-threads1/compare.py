"""The 1-thread rerun of the SmolLM2 judge against the first run: each evaluation's accuracy in both, and how many
answers changed (the same instruction on the same window id, answered True in one run and not in the other).
Usage: python docs/results/smollm2-judge-threads1/compare.py FIRST RERUN > compare.md

FIRST and RERUN: folders with NAME.json and NAME.completions.jsonl (eval-decision's --json and --completions), the
first run's committed evals/ and the rerun's folder. Each NAME found in both is compared, on the cases the rerun
judged (a rerun on fewer windows is compared on those); PAIRS sets a rerun's evaluation beside a first-run one of
another name. Accuracies are counted here from the windows' labels (the test windows: datasets/decision/test.jsonl;
validation: RERUN/validation/test.jsonl, or the committed copy RERUN/validation-windows.jsonl; their labels are
the first run's). Evaluations copied from the first run
(byte for byte the same completions) are left out.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

PAIRS = {"val-shipped-calibrated-50": "val-calibrated-50",  # the first run's adapter judged on the rerun's machine
         "test25-shipped-calibrated-50": "test-calibrated-50", "test25r-shipped-calibrated-50": "test-calibrated-50"}


def answers(path: Path) -> dict[tuple[str, str], bool | None]:
    """(instruction, window id) -> the parsed answer (None where it failed)."""
    out = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        out[(r["instruction"], r["window_id"])] = r["answer"]
    return out


def labels(windows: Path, report: dict) -> dict[tuple[str, str], bool]:
    """(instruction, window id) -> the label, from the windows file and the report's instruction keys."""
    key = {v["instruction"]: k for k, v in report["per_instruction"].items()}
    out = {}
    for line in windows.read_text().splitlines():
        w = json.loads(line)
        for text, k in key.items():
            out[(text, w["id"])] = bool(w["labels"][k])
    return out


def main(first: Path, rerun: Path) -> None:
    print("| evaluation (rerun) | first run | cases | first run % | rerun % | answers changed | changed per instruction |")
    print("|---|---|---|---|---|---|---|")
    for p in sorted(rerun.glob("*.completions.jsonl")):
        name = p.name.removesuffix(".completions.jsonl")
        base = PAIRS.get(name, name)
        if not (first / f"{base}.completions.jsonl").is_file() or not (rerun / f"{name}.json").is_file():
            continue
        if p.read_bytes() == (first / f"{base}.completions.jsonl").read_bytes():
            continue  # copied from the first run (run.sh's REUSE), not judged again
        a, b = answers(first / f"{base}.completions.jsonl"), answers(p)
        if not b.keys() <= a.keys():
            raise SystemExit(f"{name}: the rerun judged cases the first run did not; compare the same windows")
        report = json.loads((rerun / f"{name}.json").read_text())
        windows = (Path("datasets/decision/test.jsonl") if name.startswith("test") else
                   next(p for p in (rerun / "validation" / "test.jsonl", rerun / "validation-windows.jsonl") if p.is_file()))
        lab = labels(windows, report)
        acc = [100 * sum(r[k] is lab[k] for k in b) / len(b) for r in (a, b)]
        changed = [k for k in b if a[k] != b[k]]
        per: dict[str, int] = {}
        for instruction, _ in changed:
            per[instruction] = per.get(instruction, 0) + 1
        detail = "; ".join(f"{i} {n}" for i, n in sorted(per.items(), key=lambda x: -x[1])) or "none"
        print(f"| {name} | {base} | {len(b)} | {acc[0]:.2f} | {acc[1]:.2f} | {len(changed)} | {detail} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
