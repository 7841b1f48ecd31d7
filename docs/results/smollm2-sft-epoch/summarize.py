"""One epoch of SFT against 40 steps, for SmolLM2-135M: validation first (the rule), then B' and the twin's verdicts.
Usage: python docs/results/smollm2-sft-epoch/summarize.py RUN OUT COMMIT [FORTY_VAL] [FORTY_BPRIME] [TWIN]

RUN: run.sh's folder (sft-sK.val.f32.json, sft-sK.bprime.f32.json, sft-sK.bprime.q5_k_m.json); FORTY_VAL: the 40-step
models' validation files (runs/smollm2-driver, validate.sh); FORTY_BPRIME: their B' files (runs/smollm2-grpo,
sft-sK.f32.json); TWIN: twin.sh's folder (NAME.twin.json for each B' completions file). Writes OUT/smollm2-sft-epoch.json
(commit, command, headline: rxr results-index), OUT/table.md and the evaluations under OUT/evals.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("grpo_summary", HERE.parent / "smollm2-grpo" / "summarize.py")
assert _spec and _spec.loader
_grpo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_grpo)
row, ms = _grpo.row, _grpo.ms
_spec2 = importlib.util.spec_from_file_location("twin_table", HERE.parent / "smollm2-driver" / "twin_table.py")
assert _spec2 and _spec2.loader
_twin = importlib.util.module_from_spec(_spec2)
_spec2.loader.exec_module(_twin)
twin = _twin.twin  # the twin's figures on one B' evaluation (twin.sh)
SEEDS = (0, 1, 2)
COLS = ("centerline", "speed", "reverse", "smooth")


def line(name: str, r: dict, t: dict | None = None) -> str:
    pb = r["per_behaviour"]
    out = (f"| {name} | {r['improvement']:+.1f} | " + " | ".join(f"{pb[k]:+.1f}" for k in COLS) +
           f" | {r['extraction_failures']} | {r['wall_hits']} | {r['answers_without_a_lap']} | {r['distinct_sets']} | "
           f"{r['sets_answering_two_behaviours']} | {r['reverse_with_negative_v_max']} |")
    if t is not None:
        out += f" {t['improvement']:+.1f} | {t['rejected']} | {t['wall_hits']} | {t['reverse_accepted']} |"
    return out


def main(run: Path, out: Path, commit: str, forty_val: Path, forty_b: Path, twins: Path) -> None:
    val = {("40", s): row(forty_val / f"sft-s{s}.val.json") for s in SEEDS if (forty_val / f"sft-s{s}.val.json").is_file()}
    val |= {("75", s): row(run / f"sft-s{s}.val.f32.json") for s in SEEDS if (run / f"sft-s{s}.val.f32.json").is_file()}
    means = {n: [r["improvement"] for (k, _), r in val.items() if k == n] for n in ("40", "75")}
    # the rule fixed before the run: the step count with the higher mean validation improvement over the SFT seeds
    winner = max((n for n in means if means[n]), key=lambda n: statistics.mean(means[n]))
    bp = {("40", s, "f32"): (row(forty_b / f"sft-s{s}.f32.json"), twin(twins / f"sft-s{s}.f32.twin.json"))
          for s in SEEDS if (forty_b / f"sft-s{s}.f32.json").is_file()}
    for s in SEEDS:
        for q in ("f32", "q5_k_m"):
            f = run / f"sft-s{s}.bprime.{q}.json"
            if f.is_file():
                bp[("75", s, q)] = (row(f), twin(twins / f"sft-s{s}.bprime.{q}.twin.json"))
    bmeans = {(n, q): [r["improvement"] for (k, _, qq), (r, _) in bp.items() if k == n and qq == q]
              for n in ("40", "75") for q in ("f32", "q5_k_m")}
    headline = (f"SmolLM2-135M SFT, 40 steps vs one epoch (75), 3 SFT seeds: validation {ms(means['40'])} vs "
                f"{ms(means['75'])} % (rule picks {winner} steps); B' f32 {ms(bmeans[('40', 'f32')])} vs "
                f"{ms(bmeans[('75', 'f32')])} %, one epoch Q5_K_M {ms(bmeans[('75', 'q5_k_m')])} %")
    head = ("| model | % | centerline | speed | reverse | smooth | extraction failures | wall hits | answers scored the "
            "no-lap penalty | distinct sets | sets answering two behaviours | reverse with v_max < 0 |")
    lines = ["Validation (mixed-100, 20 generated phrasings, seed 2000; f32 GGUF):", "", head, "|" + "---|" * 12]
    lines += [line(f"{k} steps, SFT seed {s}", r) for (k, s), r in sorted(val.items())]
    lines += ["", f"Mean ± sd over the SFT seeds: 40 steps {ms(means['40'])}, 75 steps {ms(means['75'])}; the rule picks "
              f"**{winner} steps**.", "", "B' (Grand Tour, paper protocol), with the digital twin's verdicts on the same "
              "answers (twin.sh):", "",
              head + " % with the twin | rejected | wall hits with the twin | reverse answers the twin accepts |",
              "|" + "---|" * 16]
    lines += [line(f"{k} steps, SFT seed {s}, {q}", r, t) if t else line(f"{k} steps, SFT seed {s}, {q}", r) + " - | - | - | - |"
              for (k, s, q), (r, t) in sorted(bp.items())]
    lines += ["", headline]
    (out / "evals").mkdir(parents=True, exist_ok=True)
    for f in list(run.glob("*.json")) + list(run.glob("*.completions.jsonl")):
        shutil.copyfile(f, out / "evals" / f.name)
    summary = {"commit": commit, "command": "bash docs/results/smollm2-sft-epoch/run.sh; bash "
               "docs/results/smollm2-driver/twin.sh", "protocol": "paper", "headline": headline, "winner_steps": winner,
               "validation": [{"steps": k, "sft_seed": s} | r for (k, s), r in sorted(val.items())],
               "bprime": [{"steps": k, "sft_seed": s, "quant": q, "twin": t} | r for (k, s, q), (r, t) in sorted(bp.items())],
               "seconds": _grpo._seconds(run / "log.txt")}
    (out / "smollm2-sft-epoch.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    a = sys.argv[1:]
    main(Path(a[0]), Path(a[1]), a[2], Path(a[3] if len(a) > 3 else "runs/smollm2-driver"),
         Path(a[4] if len(a) > 4 else "runs/smollm2-grpo"), Path(a[5] if len(a) > 5 else "runs/twin"))
