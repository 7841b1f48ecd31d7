"""eval-decision: accuracy of a judge model per instruction and overall (the paper's decision table).

Every window is paired with all eight instructions; a case is correct when
the parsed True/False equals the rule label. Unparseable answers count as
wrong (and are counted as extraction failures), as in the paper.
"""

from __future__ import annotations

import time

from robotxr1_cli.datagen.labels import INSTRUCTIONS, cases


def run_eval_decision(judge, windows: list[dict], progress=None) -> dict:
    """The judge's accuracy (%) on each window paired with all eight instructions, overall and per instruction.

    An unparsed answer counts as wrong and as an extraction failure; the always-False baseline is reported beside it.
    """
    t0 = time.perf_counter()
    cs = cases(windows)
    answers = judge.judge_many([(text, w) for _, text, w, _ in cs], progress=progress)
    per = {}
    for k, text in INSTRUCTIONS.items():
        rows = [(a, lab) for (kk, _, _, lab), a in zip(cs, answers) if kk == k]
        per[k] = {"instruction": text, "cases": len(rows),
                  "accuracy_pct": 100.0 * sum(a is not None and a == lab for a, lab in rows) / max(len(rows), 1),
                  "true": sum(lab for _, lab in rows), "false": sum(not lab for _, lab in rows),
                  "failures": sum(a is None for a, _ in rows)}
    correct = sum(a is not None and a == lab for (_, _, _, lab), a in zip(cs, answers))
    return {"model": judge.name, "windows": len(windows), "cases": len(cs),
            "accuracy_pct": 100.0 * correct / max(len(cs), 1),
            "extraction_failures": sum(a is None for a in answers),
            "always_false_baseline_pct": 100.0 * sum(not lab for *_, lab in cs) / max(len(cs), 1),
            "per_instruction": per, "wall_seconds": round(time.perf_counter() - t0, 2)}
