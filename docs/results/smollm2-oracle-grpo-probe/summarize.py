"""The probe's evaluations beside the shipped driver's (SFT seed 2 of the 150-step oracle run), with the GRPO run's
per-step log. Usage: python docs/results/smollm2-oracle-grpo-probe/summarize.py PROBE SFT_RUN OUT COMMIT
PROBE: run.sh's folder; SFT_RUN: runs/smollm2-oracle150 (oracle-s2.{val,bprime}.f32.*). Writes OUT/table.md,
OUT/smollm2-oracle-grpo-probe.json (for rxr results-index) and OUT/evals."""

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
row = _grpo.row
BP = "B'"
COLS = ("centerline", "speed", "reverse", "smooth")


def completions(path: Path) -> list[str]:
    return [json.loads(line)["completion"] for line in path.read_text().splitlines() if line.strip()]


def main(probe: Path, sft: Path, out: Path, commit: str) -> None:
    lines = ["| evaluation | model | % | " + " | ".join(COLS) + " | extraction failures | wall hits | distinct sets | "
             "sets answering two behaviours | reverse answers the twin accepts | answers that differ from SFT |",
             "|" + "---|" * 12]
    figures = {}
    for label, key in (("validation", "val"), (BP, "bprime")):
        a, b = row(sft / f"oracle-s2.{key}.f32.json"), row(probe / f"grpo.{key}.f32.json")
        differ = sum(x != y for x, y in zip(completions(sft / f"oracle-s2.{key}.f32.completions.jsonl"),
                                            completions(probe / f"grpo.{key}.f32.completions.jsonl"), strict=True))
        figures[label] = {"sft": a["improvement"], "sft_grpo": b["improvement"], "answers_differ": differ}
        for name, r, d in (("SFT (the shipped driver)", a, "-"), ("SFT + 12 GRPO steps", b, f"{differ}/20")):
            lines.append(f"| {label} | {name} | {r['improvement']:+.2f} | " +
                         " | ".join(f"{r['per_behaviour'][k]:+.1f}" for k in COLS) +
                         f" | {r['extraction_failures']} | {r['wall_hits']} | {r['distinct_sets']} | "
                         f"{r['sets_answering_two_behaviours']} | {r['reverse_twin_accepts']} | {d} |")
    steps = [json.loads(x) for x in (probe / "grpo" / "metrics.jsonl").read_text().splitlines() if x.strip()]
    steps = [s for s in steps if "step_seconds" in s]
    asked = {}  # step -> (track, behaviour) of the prompt its 4 answers were sampled for
    for x in (probe / "grpo" / "completions.jsonl").read_text().splitlines():
        if x.strip():
            c = json.loads(x)
            asked.setdefault(c["step"], (c["track"], c["behaviour"]))
    lines += ["", "| step | track | behaviour | reward std of the 4 answers | R_drive mean | grad norm | answer tokens | s |",
              "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {s['step']} | {' | '.join(asked.get(s['step'], ('?', '?')))} | {s['reward_std']:.3g} | {s['rewards/r_drive/mean']:.3f} | {s['grad_norm']:.3g} | "
              f"{s['completion_length']:.0f} | {s['step_seconds']:.0f} |" for s in steps]
    zero = sum(s["frac_reward_zero_std"] == 1.0 for s in steps)
    headline = (f"probe: 12 grpo-mpc steps from the shipped SmolLM2 driver (1 SFT seed, 1 GRPO seed): validation "
                f"{figures['validation']['sft']:+.1f} -> {figures['validation']['sft_grpo']:+.1f} %, B' "
                f"{figures[BP]['sft']:+.1f} -> {figures[BP]['sft_grpo']:+.1f} %; "
                f"answers that differ {figures['validation']['answers_differ']}/20 and "
                f"{figures[BP]['answers_differ']}/20; {zero} of {len(steps)} steps without reward spread")
    lines += ["", f"Mean step {statistics.mean(s['step_seconds'] for s in steps):.1f} s.", "", headline]
    (out / "evals").mkdir(parents=True, exist_ok=True)
    for f in sorted(probe.glob("grpo.*.json")) + sorted(probe.glob("grpo.*.completions.jsonl")):
        shutil.copyfile(f, out / "evals" / f.name)
    shutil.copyfile(probe / "grpo" / "metrics.jsonl", out / "evals" / "grpo.metrics.jsonl")
    shutil.copyfile(probe / "grpo" / "completions.jsonl", out / "evals" / "grpo.train-completions.jsonl")
    summary = {"commit": commit, "command": "bash docs/results/smollm2-oracle-grpo-probe/run.sh", "protocol": "paper",
               "headline": headline, "figures": figures,
               "seconds": _grpo._seconds(probe / "log.txt")}
    (out / "smollm2-oracle-grpo-probe.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4])
