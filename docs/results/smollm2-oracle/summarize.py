"""SmolLM2-135M taught by the oval's oracle against the paper's data: validation first (the rules), then B'.
Usage: python docs/results/smollm2-oracle/summarize.py RUN OUT COMMIT

RUN: run.sh's folder (oracle-sK.val.f32.json, oracle-sK.bprime.f32.json, oracle-sK.bprime.q5_k_m.json). The paper-data
rows are the published ones: 40 steps from docs/results/smollm2-driver (validation) and smollm2-grpo (B'), 75 steps
from smollm2-sft-epoch. Writes OUT/smollm2-oracle.json (commit, command, headline: rxr results-index), OUT/table.md
and the evaluations under OUT/evals. Prints the model the driver rule picks as the last line.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE.parent
_spec = importlib.util.spec_from_file_location("grpo_summary", RESULTS / "smollm2-grpo" / "summarize.py")
assert _spec and _spec.loader
_grpo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_grpo)
row, ms = _grpo.row, _grpo.ms
SEEDS = (0, 1, 2)
COLS = ("centerline", "speed", "reverse", "smooth")
HEAD = ("| model | % | centerline | speed | reverse | smooth | extraction failures | wall hits | answers scored the "
        "no-lap penalty | distinct sets | sets answering two behaviours | reverse with v_max < 0 | reverse answers the "
        "twin accepts |")


def line(name: str, r: dict) -> str:
    pb = r["per_behaviour"]
    return (f"| {name} | {r['improvement']:+.1f} | " + " | ".join(f"{pb[k]:+.1f}" for k in COLS) +
            f" | {r['extraction_failures']} | {r['wall_hits']} | {r['answers_without_a_lap']} | {r['distinct_sets']} | "
            f"{r['sets_answering_two_behaviours']} | {r['reverse_with_negative_v_max']} | {r['reverse_twin_accepts']} |")


def candidates(run: Path) -> dict[str, Path]:
    """Every validation file of every SmolLM2 driver candidate so far, by name."""
    c = {f"paper data 40 steps, {f.name.split('.')[0]}": f
         for f in sorted((RESULTS / "smollm2-driver" / "evals").glob("[gs]*-s*.val.json"))}
    c |= {f"paper data 75 steps, {f.name.split('.')[0]}": f
          for f in sorted((RESULTS / "smollm2-sft-epoch" / "evals").glob("sft-s*.val.f32.json"))}
    c |= {f"oval oracle 40 steps, {f.name.split('.')[0]}": f for f in sorted(run.glob("oracle-s*.val.f32.json"))}
    return c


def main(run: Path, out: Path, commit: str) -> None:
    val = {name: row(f) for name, f in candidates(run).items()}
    groups = {"paper data 40 steps": [r["improvement"] for n, r in val.items() if n.startswith("paper data 40 steps, sft")],
              "oval oracle 40 steps": [r["improvement"] for n, r in val.items() if n.startswith("oval oracle")]}
    # rule 1 (recipe): the teacher with the higher mean validation improvement over SFT seeds 0, 1, 2
    recipe = max((g for g in groups if groups[g]), key=lambda g: statistics.mean(groups[g]))
    # rule 2 (driver): the highest validation improvement with 0 extraction failures, over every candidate
    ok = {n: r for n, r in val.items() if r["extraction_failures"] == 0}
    chosen = max(ok, key=lambda n: ok[n]["improvement"])
    bp: dict[str, dict] = {}
    for s in SEEDS:
        f = RESULTS / "smollm2-grpo" / "evals" / f"sft-s{s}.f32.json"
        if f.is_file():
            bp[f"paper data 40 steps, sft-s{s}, f32"] = row(f)
    for s in SEEDS:
        for q in ("f32", "q5_k_m"):
            f = run / f"oracle-s{s}.bprime.{q}.json"
            if f.is_file():
                bp[f"oval oracle 40 steps, oracle-s{s}, {q}"] = row(f)
    bmeans = {(g, q): [r["improvement"] for n, r in bp.items() if n.startswith(g) and n.endswith(q)]
              for g in groups for q in ("f32", "q5_k_m")}
    headline = (f"SmolLM2-135M SFT, the oval oracle's answers vs the paper's, 3 SFT seeds each: validation "
                f"{ms(groups['oval oracle 40 steps'])} vs {ms(groups['paper data 40 steps'])} % (rule picks "
                f"{recipe}); B' f32 {ms(bmeans[('oval oracle 40 steps', 'f32')])} vs "
                f"{ms(bmeans[('paper data 40 steps', 'f32')])} %, oracle Q5_K_M "
                f"{ms(bmeans[('oval oracle 40 steps', 'q5_k_m')])} %")
    lines = ["Validation (mixed-100, 20 generated phrasings, seed 2000; f32 GGUF), every driver candidate:", "", HEAD,
             "|" + "---|" * 13]
    lines += [line(n, r) for n, r in val.items()]
    lines += ["", "Mean ± sd over SFT seeds 0, 1, 2: " + "; ".join(f"{g} {ms(v)}" for g, v in groups.items()) +
              f". Rule 1 picks **{recipe}**; rule 2 (the driver) picks **{chosen}**.", "",
              "B' (Grand Tour, paper protocol):", "", HEAD, "|" + "---|" * 13]
    lines += [line(n, r) for n, r in bp.items()]
    lines += ["", headline]
    (out / "evals").mkdir(parents=True, exist_ok=True)
    for f in list(run.glob("*.json")) + list(run.glob("*.completions.jsonl")):
        shutil.copyfile(f, out / "evals" / f.name)
    summary = {"commit": commit, "command": "bash docs/results/smollm2-oracle/run.sh", "protocol": "paper",
               "headline": headline, "recipe_rule": recipe, "driver_rule": chosen,
               "validation": [{"name": n} | r for n, r in val.items()],
               "bprime": [{"name": n} | r for n, r in bp.items()], "seconds": _grpo._seconds(run / "log.txt")}
    (out / "smollm2-oracle.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(chosen)


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3])
