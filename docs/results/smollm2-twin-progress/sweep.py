"""The twin's stall threshold, chosen on validation verdicts, and the B' table with it.

    python sweep.py choose VAL_FOLDER CHOICE.json
    python sweep.py table OUT_FOLDER REPORT_DIR COMMIT

``choose`` reads the eval-control --verify reports of the validation answer sets. Each verified prompt carries
its check's distance and duration, and the stall rule is a function of those alone (the check drives its whole
horizon either way), so the shielded improvement for every candidate threshold follows from one run per set.
The figure at the threshold the runs used must equal what eval-control reported; the script stops if not.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from statistics import mean, stdev

from robotxr1_cli.env.twin import TwinConfig, intent_of, pace_needed

CANDIDATES = (0.0, 0.25, 0.5, 1.0)
SAFETY = ("contact", "solver", "forward", "backward")  # verdicts that no threshold changes


def shielded(report: dict, threshold: float) -> tuple[float, int]:
    """The shielded improvement (rejected answers keep the defaults) at ``threshold``, and the rejections."""
    verdicts = {p["prompt"]: p for p in report["verified"]["prompts"]}
    per_behaviour, rejected = [], 0
    cfg = TwinConfig(min_speed=threshold)
    for b, bd in report["behaviours"].items():
        imps = []
        for p in bd["prompts"]:
            if p.get("params") is None:  # an extraction failure is left out, as eval-control does
                continue
            v = verdicts[p["prompt"]]
            ok = v["problem"] not in SAFETY
            need = pace_needed(intent_of(b, p["reference"] if bd["metric"] == "E_V" else None), cfg)
            if ok and need > 0 and v["driven_s"] > 0 and v["driven_m"] / v["driven_s"] < need:
                ok = False
            rejected += not ok
            imps.append(p["improvement_pct"] if ok else 0.0)
        if imps:
            per_behaviour.append(mean(imps))
    return mean(per_behaviour), rejected


def choose(val: Path, out: Path) -> None:
    reports = {f.stem: json.loads(f.read_text()) for f in sorted(val.glob("*.json"))}
    if not reports:
        sys.exit(f"no eval-control reports in {val}")
    for name, r in reports.items():  # the offline rule must agree with eval-control's own
        got, _ = shielded(r, r["verified"]["min_speed"])
        if abs(got - r["verified"]["improvement_pct"]) > 1e-6:
            sys.exit(f"{name}: offline {got} differs from eval-control's {r['verified']['improvement_pct']}")
    rows = {}
    for t in CANDIDATES:
        per = {n: shielded(r, t) for n, r in reports.items()}
        rows[t] = {"mean": mean(v[0] for v in per.values()), "sd": stdev(v[0] for v in per.values()),
                   "rejected": sum(v[1] for v in per.values()), "per_set": {n: round(v[0], 2) for n, v in per.items()}}
    best = max(rows[t]["mean"] for t in CANDIDATES)
    chosen = min(t for t in CANDIDATES if rows[t]["mean"] == best)
    no_twin = {n: r["improvement_pct"] for n, r in reports.items()}
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"candidates": list(CANDIDATES), "chosen": chosen, "rows": rows,
                               "no_twin": no_twin, "sets": list(reports)}, indent=1))
    tmp.replace(out)
    print(f"| min_speed m/s | mean shielded validation % (9 sets) | sd | rejected answers (of {20 * len(reports)}) |")
    print("|---|---|---|---|")
    for t in CANDIDATES:
        mark = " (chosen)" if t == chosen else ""
        print(f"| {t:g}{mark} | {rows[t]['mean']:+.1f} | {rows[t]['sd']:.1f} | {rows[t]['rejected']} |")
    print(f"without the twin: {mean(no_twin.values()):+.1f} ± {stdev(no_twin.values()):.1f}")


OLD_TWIN = {  # the same answer sets checked by the twin before these rules (safety and reverse only)
    "sft-s0.f32": "smollm2-driver/evals/twin/sft-s0.f32", "sft-s1.f32": "smollm2-driver/evals/twin/sft-s1.f32",
    "sft-s2.f32": "smollm2-driver/evals/twin/sft-s2.f32",
    "grpo-s0-g0.f32": "smollm2-driver/evals/twin/grpo-s0-g0.f32",
    "grpo-s1-g0.f32": "smollm2-driver/evals/twin/grpo-s1-g0.f32",
    "grpo-s2-g0.f32": "smollm2-driver/evals/twin/grpo-s2-g0.f32",
    "driver.f32": "smollm2-driver/evals/twin/driver.bprime.f32",
    "driver.q5_k_m": "smollm2-driver/evals/twin/driver.bprime.q5_k_m",
    "driver.hf": "smollm2-driver/evals/twin/driver.bprime.hf",
    **{f"epoch-sft-s{s}.{q}": f"smollm2-sft-epoch/evals/twin/sft-s{s}.bprime.{q}"
       for s in range(3) for q in ("f32", "q5_k_m")},
}


def table(out: Path, results: Path, commit: str) -> None:
    lines = [f"B' (Grand Tour, paper protocol), commit `{commit}`: each answer set replayed, the twin's verdicts "
             "from the protocol's start; a rejected answer keeps the default parameters.", "",
             "| answers | without the twin % | twin before (safety, reverse) % | twin with the stall and backward "
             "rules % | rejected: safety / forward / backward / stall | wall hits with the twin |",
             "|---|---|---|---|---|---|"]
    summary = {}
    for name, old in OLD_TWIN.items():
        f = out / "bprime" / f"{name}.json"
        if not f.exists():
            continue
        r = json.loads(f.read_text())
        o = json.loads((results / f"{old}.twin.json").read_text())
        reasons = r["verified"]["reasons"]
        hits = sum(b["wall_hits"] for b in r["verified"]["behaviours"].values())
        summary[name] = {"no_twin": r["improvement_pct"], "old_twin": o["verified"]["improvement_pct"],
                         "new_twin": r["verified"]["improvement_pct"], "reasons": reasons, "wall_hits": hits}
        lines.append(f"| {name} | {r['improvement_pct']:+.1f} | {o['verified']['improvement_pct']:+.1f} | "
                     f"{r['verified']['improvement_pct']:+.1f} | "
                     f"{reasons.get('contact', 0) + reasons.get('solver', 0)} / {reasons.get('forward', 0)} / "
                     f"{reasons.get('backward', 0)} / {reasons.get('stall', 0)} | {hits} |")
    seeds = [summary[f"sft-s{s}.f32"] for s in range(3) if f"sft-s{s}.f32" in summary]
    seeds += [summary[f"epoch-sft-s{s}.f32"] for s in range(3) if f"epoch-sft-s{s}.f32" in summary]
    if len(seeds) > 1:
        lines += ["", f"The {len(seeds)} SFT models (40 steps and one epoch, 3 seeds each, f32), mean ± sd: "
                  + ", ".join(f"{k.replace('_', ' ')} {mean(s[k] for s in seeds):+.1f} ± {stdev(s[k] for s in seeds):.1f}"
                              for k in ("no_twin", "old_twin", "new_twin"))]
    text = "\n".join(lines) + "\n"
    (out / "table.md").write_text(text)
    (out / "bprime.json").write_text(json.dumps(summary, indent=1))
    print(text)


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "choose":
        choose(Path(sys.argv[2]), Path(sys.argv[3]))
    elif len(sys.argv) == 5 and sys.argv[1] == "table":
        table(Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4])
    else:
        sys.exit(__doc__)
