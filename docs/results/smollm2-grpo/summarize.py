"""Rows of docs/results/smollm2-grpo from a run folder of run.sh: each model's B' figures, and SFT+GRPO against SFT
paired by SFT seed. Usage: python docs/results/smollm2-grpo/summarize.py RUN_FOLDER OUT_FOLDER COMMIT [COMMAND]
(COMMAND: how the run was made, default ``bash docs/results/smollm2-grpo/run.sh``)

Writes OUT_FOLDER/smollm2-grpo.json (with the commit and the command, for rxr results-index), OUT_FOLDER/table.md and
copies each evaluation with its completions into OUT_FOLDER/evals (report.md is written by hand around table.md).
"""

from __future__ import annotations

import json
import re
import shutil
import statistics
import sys
from pathlib import Path

PENALTY = 69.0  # an error at or above it is the no-lap penalty (69.69)
_TWIN_CACHE: dict = {}  # the twin's verdicts, shared across models (equal answers are checked once)


def reverse_twin(ev: dict) -> str:
    """How many reverse prompts' answers the digital twin accepts as reversing, checked from the paper protocol's
    start on the evaluation's track (the check deploy-chat makes before a reverse answer reaches the car)."""
    from robotxr1_cli.env.rollout import RolloutConfig
    from robotxr1_cli.env.twin import Intent, check_from_start

    answers = [p.get("params") for p in ev["behaviours"]["reverse"]["prompts"]]
    verdicts = check_from_start(RolloutConfig(track=ev["track"], protocol="paper"),
                                [(a, Intent("reverse")) for a in answers], workers=1, cache=_TWIN_CACHE)
    return f"{sum(bool(v and v.ok) for v in verdicts)}/{len(answers)}"


def row(path: Path) -> dict:
    """One evaluation's figures: improvement, per behaviour, failures, and what its answers did."""
    ev = json.loads(path.read_text())
    prompts = [(b, p) for b, v in ev["behaviours"].items() for p in v["prompts"]]
    sets = [json.dumps(p.get("params") or {}, sort_keys=True) for _, p in prompts]
    behaviours_of: dict[str, set] = {}
    for (b, _), s in zip(prompts, sets, strict=True):
        behaviours_of.setdefault(s, set()).add(b)
    reverse = [p for b, p in prompts if b == "reverse"]
    return {
        "improvement": ev["improvement_pct"], "extraction_failures": ev["extraction_failures"],
        "wall_hits": sum(v.get("wall_hits", 0) for v in ev["behaviours"].values()),
        "per_behaviour": {b: v["improvement_pct"] for b, v in ev["behaviours"].items()},
        "answers_better_than_default": sum(p["error"] < p["baseline"] for _, p in prompts),
        "answers_without_a_lap": sum(p["error"] >= PENALTY for _, p in prompts),
        "distinct_sets": len(set(sets)),
        "sets_answering_two_behaviours": sum(len(v) > 1 for v in behaviours_of.values()),
        "reverse_with_negative_v_max": f"{sum((p.get('params') or {}).get('v_max', 0) < 0 for p in reverse)}/{len(reverse)}",
        "reverse_twin_accepts": reverse_twin(ev),
        "seconds": ev.get("wall_seconds"),
    }


def wall_seconds(log: Path) -> int | None:
    """Seconds from the first to the last [HH:MM:SS] stamp of a log (runs side by side: the wall, not their sum)."""
    stamps = [line[1:9] for line in log.read_text().splitlines() if line.startswith("[") and line[9:10] == "]"]
    if len(stamps) < 2:
        return None
    h0, m0, s0 = map(int, stamps[0].split(":"))
    h1, m1, s1 = map(int, stamps[-1].split(":"))
    return ((h1 - h0) * 3600 + (m1 - m0) * 60 + (s1 - s0)) % 86400


def ms(xs: list[float]) -> str:
    if not xs:
        return "-"
    return f"{statistics.mean(xs):+.1f} ± {statistics.stdev(xs):.1f}" if len(xs) > 1 else f"{xs[0]:+.1f}"


def main(run: Path, out: Path, commit: str, command: str = "bash docs/results/smollm2-grpo/run.sh") -> None:
    rows, pairs = [], []
    for sft in sorted(run.glob("sft-s*.f32.json")):
        seed = int(re.search(r"sft-s(\d+)", sft.name).group(1))
        base = row(sft) | {"name": f"SFT seed {seed}", "model": "sft", "sft_seed": seed, "grpo_seed": None}
        rows.append(base)
        for g in sorted(run.glob(f"grpo-s{seed}-g*.f32.json")):
            gseed = int(re.search(r"-g(\d+)", g.name).group(1))
            r = row(g) | {"name": f"SFT seed {seed} + GRPO seed {gseed}", "model": "sft+grpo", "sft_seed": seed,
                          "grpo_seed": gseed}
            rows.append(r)
            pairs.append({"sft_seed": seed, "grpo_seed": gseed, "sft": base["improvement"],
                          "sft_grpo": r["improvement"], "gain": r["improvement"] - base["improvement"]})
    sft = [r["improvement"] for r in rows if r["model"] == "sft"]
    grpo = [r["improvement"] for r in rows if r["model"] == "sft+grpo"]
    gains = [p["gain"] for p in pairs]
    spread = statistics.stdev(grpo) if len(grpo) > 1 else None
    helps = None if spread is None else statistics.mean(grpo) - statistics.mean(sft) > 2 * spread
    per_sft = [sum(p["sft_seed"] == r["sft_seed"] for p in pairs) for r in rows if r["model"] == "sft"]
    lo, hi = min(per_sft, default=0), max(per_sft, default=0)
    g_text = str(lo) if lo == hi else f"{lo}-{hi}"
    headline = (f"SmolLM2-135M paper recipe, {len(sft)} SFT seeds x {g_text} GRPO seeds each ({len(grpo)} SFT+GRPO "
                f"models), B' % (f32): SFT {ms(sft)} -> "
                f"SFT+GRPO {ms(grpo)}; paired gain {ms(gains)}; beats SFT by twice the spread: "
                f"{'yes' if helps else 'no' if helps is not None else '-'}")
    (out / "evals").mkdir(parents=True, exist_ok=True)
    for f in list(run.glob("*.f32.json")) + list(run.glob("*.f32.completions.jsonl")):
        shutil.copyfile(f, out / "evals" / f.name)
    summary = {"commit": commit, "command": command, "protocol": "paper",
               "headline": headline, "rows": rows, "pairs": pairs, "sft_mean_sd": ms(sft), "grpo_mean_sd": ms(grpo),
               "gain_mean_sd": ms(gains), "closed_loop_helps": helps,
               "seconds": _seconds(run / "log.txt")}  # the timed commands' sum (runs may span days)
    (out / "smollm2-grpo.json").write_text(json.dumps(summary, indent=1) + "\n")
    head = ("| model | improvement % | centerline | speed | reverse | smooth | extraction failures | wall hits | "
            "answers better than the default (of 20) | answers scored the no-lap penalty | distinct parameter sets | "
            "sets answering two behaviours | reverse prompts answered with v_max < 0 | reverse answers the twin accepts |")
    lines = [head, "|" + "---|" * 14]
    for r in rows:
        pb = r["per_behaviour"]
        lines.append(f"| {r['name']} | {r['improvement']:+.1f} | " + " | ".join(f"{pb[b]:+.1f}" for b in
                     ("centerline", "speed", "reverse", "smooth")) + f" | {r['extraction_failures']} | {r['wall_hits']}"
                     f" | {r['answers_better_than_default']} | {r['answers_without_a_lap']} | {r['distinct_sets']} | "
                     f"{r['sets_answering_two_behaviours']} | {r['reverse_with_negative_v_max']} | "
                     f"{r['reverse_twin_accepts']} |")
    (out / "table.md").write_text("\n".join(lines) + "\n\n" + headline + "\n")
    print("\n".join(lines) + "\n\n" + headline)


def _seconds(log: Path) -> int | None:
    """The sum of the timed commands' seconds in run.sh's log (its "  N s: command" lines)."""
    times = re.findall(r"^\[[\d:]+\]\s+(\d+) s: ", log.read_text(), re.M) if log.is_file() else []
    return sum(int(t) for t in times) if times else None


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), *sys.argv[3:5])
