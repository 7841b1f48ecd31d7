"""Does a judge's answer follow from its own reasoning? An audit of decision completions.

The 'rules' SFT answers (labels.explain) teach a judge to state the numbers an instruction's rule reads (a mean,
a largest value, a sign count, whether the car moves), then to give a verdict. This module reads those numbers back
out of a completion, compares them with the window's true ones, and applies the rule to them (labels.decide): the
verdict the judge's own reasoning implies. Per instruction and overall it counts

- ``parsed``: completions whose reasoning has the instruction's sentence with its numbers;
- ``numbers_right``: of those, every stated number within ``TOLERANCE`` of the true one (counts and flags exactly);
- ``implied_right``: of those, the rule on the stated numbers gives the true label (the accuracy the judge would
  have if its answer followed its reasoning);
- ``follows``: of those, the answer equals the implied verdict;
- ``answer_right``: of all cases, the answer equals the true label (the judge's accuracy, as eval-decision).

So a judge that reads the window but answers from the instruction's base rate shows high ``implied_right`` and low
``follows``; one that misreads the numbers shows low ``numbers_right``. Only numpy and the label rules.
"""

from __future__ import annotations

import re
from typing import Any

from robotxr1_cli.datagen.labels import INSTRUCTIONS, decide, facts, labels
from robotxr1_cli.errors import BadData

TOLERANCE = 0.05  # |stated - true| for a stated mean or largest value to count as right (they are printed to 0.01)
_SIDE = r"(?: \([^)]*\))?"  # the compare reasoning's bracket after a number ('(above 0.1)'), skipped
_NUM = r"(-?\d+(?:\.\d+)?)"
_MOVE = r"(moving|not moving)"
SENTENCES: dict[str, tuple[str, tuple[str, ...]]] = {  # the sentence explain() writes, and the facts it states
    "stopped": (rf"mean s_speed is {_NUM} m/s{_SIDE} and the mean d_speed is {_NUM} m/s",
                ("mean_s_speed", "mean_d_speed")),
    "reversing": (rf"mean s_speed is {_NUM} m/s{_SIDE} and the reversing flag is (True|False)",
                  ("mean_s_speed", "reversing")),
    "forward": (rf"mean s_speed is {_NUM} m/s", ("mean_s_speed",)),
    "oscillating": (rf"d changes sign (\d+) times{_SIDE} and the largest \|d\| is {_NUM} m",
                    ("sign_changes", "max_abs_d")),
    "left_wall": (rf"mean d_left is {_NUM} m{_SIDE} and the car is {_MOVE}", ("mean_d_left", "moving")),
    "centerline": (rf"largest \|d_left - d_right\| is {_NUM} m{_SIDE} and the car is {_MOVE}",
                   ("max_wall_asym", "moving")),
    "fast": (rf"mean s_speed is {_NUM} m/s", ("mean_s_speed",)),
    "raceline": (rf"mean d is {_NUM} m{_SIDE} and the car is {_MOVE}", ("mean_d", "moving")),
}
_WORDS = {"True": True, "False": False, "moving": True, "not moving": False}
COUNTS = ("parsed", "numbers_right", "implied_right", "follows", "answer_right")


def stated(key: str, text: str) -> dict | None:
    """The facts a completion's reasoning states for instruction ``key`` (names as labels.facts), or None."""
    pattern, names = SENTENCES[key]
    m = re.search(pattern, text)
    if not m:
        return None
    out: dict = {}
    for name, g in zip(names, m.groups()):
        out[name] = _WORDS[g] if g in _WORDS else int(g) if name == "sign_changes" else float(g)
    return out


def _right(value, true) -> bool:
    if isinstance(true, (bool, int)):
        return value == true
    return abs(value - true) <= TOLERANCE


def audit(windows: list[dict], records: list[dict]) -> dict:
    """The audit of ``records`` (eval-decision's completions: instruction, window_id, completion, answer) against
    ``windows`` (labelled, each with its own id), each record matched to its window by id. Counts per instruction
    key and overall, and the shares in % (of ``parsed`` for the three that need a parsed sentence)."""
    ids = [w.get("id") for w in windows]
    if None in ids or len(set(ids)) < len(ids):
        raise BadData("the windows file has windows without an id or with the same id twice, so completions cannot be "
                      "matched to their windows; audit windows from `rxr generate-decision-dataset`")
    by_id = dict(zip(ids, windows))
    key_of = {text: key for key, text in INSTRUCTIONS.items()}
    pairs = []
    for r in records:
        if r.get("instruction") not in key_of:
            raise BadData(f"a completion's instruction {r.get('instruction')!r} is none of the eight decision "
                          "instructions; audit completions written by `rxr eval-decision --completions`")
        if r.get("window_id") not in by_id:
            raise BadData(f"window {r.get('window_id')!r} of a completion is not in the windows file; pass the "
                          "--dataset the completions were judged on")
        pairs.append((key_of[r["instruction"]], by_id[r["window_id"]], r))
    return audit_pairs(pairs)


def audit_pairs(pairs) -> dict:
    """The audit of (instruction key, window, record) triples: :func:`audit` once each record has its window
    (eval-decision pairs them by position, as it judged them). The label is the window's stored one, as
    eval-decision scores it (computed by the rules where a window stores none)."""
    per: dict[str, dict[str, Any]] = {k: {"instruction": text, "cases": 0, **{c: 0 for c in COUNTS}}
                                      for k, text in INSTRUCTIONS.items()}
    for key, w, r in pairs:
        label = bool(w["labels"][key]) if "labels" in w else labels(w)[key]
        c = per[key]
        c["cases"] += 1
        c["answer_right"] += r.get("answer") is not None and r["answer"] == label
        values = stated(key, r.get("completion") or "")
        if values is None:
            continue
        truth = facts(w)
        verdict = decide(key, values)
        c["parsed"] += 1
        c["numbers_right"] += all(_right(values[n], truth[n]) for n in values)
        c["implied_right"] += verdict == label
        c["follows"] += r.get("answer") == verdict
    overall: dict[str, Any] = {"cases": sum(c["cases"] for c in per.values()),
                               **{n: sum(c[n] for c in per.values()) for n in COUNTS}}
    for c in (*per.values(), overall):
        c.update(_shares(c))
    return {"per_instruction": per, "overall": overall, "tolerance": TOLERANCE}


def _shares(c: dict) -> dict:
    pct = lambda a, b: round(100.0 * a / b, 2) if b else None  # noqa: E731
    return {"parsed_pct": pct(c["parsed"], c["cases"]), "numbers_right_pct": pct(c["numbers_right"], c["parsed"]),
            "implied_right_pct": pct(c["implied_right"], c["parsed"]), "follows_pct": pct(c["follows"], c["parsed"]),
            "answer_right_pct": pct(c["answer_right"], c["cases"])}
