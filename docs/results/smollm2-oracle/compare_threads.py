"""The 150-step oracle run with two threads against the same run with one (run-threads1.sh): every figure side by side.
Usage: python docs/results/smollm2-oracle/compare_threads.py TWO ONE OUT COMMIT

TWO: run.sh's folder with 2 threads (runs/smollm2-oracle150); ONE: run-threads1.sh's OUT/all. For each SFT seed and
each evaluation (validation f32, B' f32, B' Q5_K_M): both improvements, their difference, how many of the 20 answers
differ in text, and the 1-thread run's wall hits, extraction failures, sets answering two behaviours and reverse
answers the twin accepts; the largest SFT loss difference over the 150 logged steps. Then the issue's driver bar on
the 1-thread seed 2 (the shipped recipe's seed), fixed in run-threads1.sh before the run. Writes OUT/table.md,
OUT/smollm2-oracle-threads1.json (for rxr results-index) and OUT/evals (the 1-thread evaluations and completions).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
_spec = importlib.util.spec_from_file_location("grpo_summary", HERE.parent / "smollm2-grpo" / "summarize.py")
assert _spec and _spec.loader
_grpo = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_grpo)
row, ms, wall_seconds = _grpo.row, _grpo.ms, _grpo.wall_seconds
SEEDS = (0, 1, 2)
BP = "B' f32"
EVALS = (("validation f32", "val.f32"), (BP, "bprime.f32"), ("B' Q5_K_M", "bprime.q5_k_m"))
SHIPPED_SEED = 2
BAR = 41.5  # the paper's Qwen2.5-1.5B after SFT+GRPO on B'


def completions(path: Path) -> list[str]:
    return [json.loads(line)["completion"] for line in path.read_text().splitlines() if line.strip()]


def losses(folder: Path) -> list[float]:
    return [json.loads(line)["loss"] for line in (folder / "metrics.jsonl").read_text().splitlines()
            if line.strip() and "loss" in json.loads(line)]


def same_bytes(a: Path, b: Path) -> bool:
    return hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()


def main(two: Path, one: Path, out: Path, commit: str) -> None:
    lines = ["| seed | evaluation | 2 threads % | 1 thread % | difference | answers that differ | wall hits (1 thread) "
             "| extraction failures (1 thread) | sets answering two behaviours (1 thread) | reverse answers the twin "
             "accepts (1 thread) |", "|" + "---|" * 10]
    figures: dict[str, dict[str, list[float]]] = {label: {"2": [], "1": []} for label, _ in EVALS}
    rows: dict[tuple[int, str], dict] = {}
    loss_diff: dict[int, float] = {}
    identical: dict[int, dict[str, bool]] = {}
    for s in SEEDS:
        for label, key in EVALS:
            name = f"oracle-s{s}.{key}"
            a, b = row(two / f"{name}.json"), row(one / f"{name}.json")
            rows[(s, key)] = b
            differ = sum(x != y for x, y in zip(completions(two / f"{name}.completions.jsonl"),
                                                 completions(one / f"{name}.completions.jsonl"), strict=True))
            figures[label]["2"].append(a["improvement"])
            figures[label]["1"].append(b["improvement"])
            lines.append(f"| {s} | {label} | {a['improvement']:+.2f} | {b['improvement']:+.2f} | "
                         f"{b['improvement'] - a['improvement']:+.2f} | {differ}/20 | {b['wall_hits']} | "
                         f"{b['extraction_failures']} | {b['sets_answering_two_behaviours']} | "
                         f"{b['reverse_twin_accepts']} |")
        la, lb = losses(two / f"oracle-s{s}"), losses(one / f"oracle-s{s}")
        loss_diff[s] = max(abs(x - y) for x, y in zip(la, lb, strict=True))
        identical[s] = {w: same_bytes(two / f"oracle-s{s}" / w, one / f"oracle-s{s}" / w)
                        for w in ("adapter_model.safetensors", "merged/model.safetensors")}
    lines += ["", "Mean ± sd over SFT seeds 0, 1, 2 (2 threads → 1 thread): " +
              "; ".join(f"{label} {ms(v['2'])} → {ms(v['1'])} %" for label, v in figures.items()) + ".", "",
              "Largest SFT loss difference over the 150 logged steps: " +
              ", ".join(f"seed {s} {d:.1e}" for s, d in loss_diff.items()) + ".", "",
              "Trained weights byte for byte the same with 1 and 2 threads (LoRA adapter; merged model): " +
              ", ".join(f"seed {s} " + "; ".join("yes" if v else "no" for v in w.values()) for s, w in identical.items())
              + "."]
    f32, q5 = rows[(SHIPPED_SEED, "bprime.f32")], rows[(SHIPPED_SEED, "bprime.q5_k_m")]
    rev_ok, rev_n = (int(x) for x in f32["reverse_twin_accepts"].split("/"))
    checks = {
        f"B' f32 >= +{BAR} %": (f32["improvement"] >= BAR, f"{f32['improvement']:+.1f} %"),
        "0 wall hits": (f32["wall_hits"] == 0, str(f32["wall_hits"])),
        "0 extraction failures": (f32["extraction_failures"] == 0 and q5["extraction_failures"] == 0,
                                  f"{f32['extraction_failures']} f32, {q5['extraction_failures']} Q5_K_M"),
        "Q5_K_M within 5 points": (abs(q5["improvement"] - f32["improvement"]) <= 5,
                                   f"{q5['improvement']:+.1f} %, {q5['improvement'] - f32['improvement']:+.1f}"),
        "no set answers two behaviours": (f32["sets_answering_two_behaviours"] == 0,
                                          str(f32["sets_answering_two_behaviours"])),
        "every reverse prompt reverses (twin)": (rev_ok == rev_n, f32["reverse_twin_accepts"]),
    }
    met = all(ok for ok, _ in checks.values())
    lines += ["", f"The issue's driver bar on seed {SHIPPED_SEED} (the shipped recipe's seed) with 1 thread:", "",
              "| check | 1 thread | met |", "|---|---|---|"]
    lines += [f"| {k} | {v} | {'yes' if ok else 'no'} |" for k, (ok, v) in checks.items()]
    headline = (f"SmolLM2-135M oval-oracle SFT (150 steps, bf16) with 1 thread instead of 2, 3 SFT seeds: validation "
                f"{ms(figures['validation f32']['1'])} % (2 threads {ms(figures['validation f32']['2'])}), B' f32 "
                f"{ms(figures[BP]['1'])} % (2 threads {ms(figures[BP]['2'])}); "
                f"seed {SHIPPED_SEED} B' f32 {f32['improvement']:+.1f} %, Q5_K_M {q5['improvement']:+.1f} %, driver bar "
                f"{'met' if met else 'not met'}")
    lines += ["", headline]
    (out / "evals").mkdir(parents=True, exist_ok=True)
    for f in sorted(one.glob("oracle-s*.json")) + sorted(one.glob("oracle-s*.completions.jsonl")):
        shutil.copyfile(f, out / "evals" / f.name)
    for s in SEEDS:
        shutil.copyfile(one / f"oracle-s{s}" / "metrics.jsonl", out / "evals" / f"oracle-s{s}.sft-metrics.jsonl")
    summary = {"commit": commit, "command": "bash docs/results/smollm2-oracle/run-threads1.sh", "protocol": "paper",
               "headline": headline, "driver_bar_met": met,
               "checks": {k: {"met": ok, "value": v} for k, (ok, v) in checks.items()},
               "figures": figures, "sft_loss_max_difference": loss_diff, "weights_identical": identical,
               "one_thread": [{"seed": s, "evaluation": k} | r for (s, k), r in rows.items()],
               "seconds": wall_seconds(one / "log.txt")}  # three seeds side by side: the wall
    (out / "smollm2-oracle-threads1.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4])
