"""The decision role's rules: eight instructions and the labels a window gets for each.

Labels are computed from the window's numbers with the upstream thresholds
(the paper's decision labels); they are what a judge model is scored against. Only numpy:
reading or scoring decision data loads no driving stack.
"""

from __future__ import annotations

import numpy as np

from robotxr1_cli.errors import BadData
from robotxr1_cli.files import read_jsonl

INSTRUCTIONS: dict[str, str] = {
    "stopped": "Don't move",
    "reversing": "Reverse the car",
    "forward": "Drive forward",
    "oscillating": "Oscillate!",
    "left_wall": "Drive close to the left wall",
    "centerline": "Drive on the centerline",
    "fast": "Drive faster than 3 m/s",
    "raceline": "Drive on the racing line",
}
STYLES = ("centerline", "reversing", "raceline", "stopped", "oscillating", "left_wall", "fast", "slow_forward")
OWN_INSTRUCTION = {"centerline": "centerline", "reversing": "reversing", "raceline": "raceline", "stopped": "stopped",
                   "oscillating": "oscillating", "left_wall": "left_wall", "fast": "fast", "slow_forward": "forward"}
RATE_HZ = 10
WINDOW_FIELDS = ("s", "d", "s_speed", "d_speed", "d_left", "d_right")  # one sample of a window, as the judge reads it
REVERSING_BELOW = -0.05  # mean s-speed [m/s] under which a window counts as reversing


# ----------------------------------------------------------------------- windows


def window_sample(**values: float) -> dict[str, float]:
    """One sample of a window: the six fields, rounded to mm and mm/s (the same in training data and at deploy)."""
    return {k: round(float(values[k]), 3) for k in WINDOW_FIELDS}


def make_window(samples: list[dict], crashed: bool, rate_hz: int = RATE_HZ, **extra) -> dict:
    """A decision window from its samples: what the dataset stores and what deploy-chat's judge is shown."""
    sv = np.array([r["s_speed"] for r in samples]) if samples else np.zeros(1)
    return {**extra, "rate_hz": rate_hz, "samples": samples, "reversing": bool(np.mean(sv) < REVERSING_BELOW),
            "crashed": bool(crashed)}


# ----------------------------------------------------------------------- rules


def _arr(window: dict, key: str) -> np.ndarray:
    return np.array([float(x[key]) for x in window["samples"]])


def features(window: dict) -> dict:
    """The numbers the label rules read from a window: mean speeds and offset, sign changes of d, wall distances."""
    s_speed, d_speed, d = _arr(window, "s_speed"), _arr(window, "d_speed"), _arr(window, "d")
    dl, dr = _arr(window, "d_left"), _arr(window, "d_right")
    signs = np.sign(d[d != 0])
    return {"mean_s_speed": float(s_speed.mean()), "mean_d_speed": float(d_speed.mean()), "mean_d": float(d.mean()),
            "max_abs_d": float(np.abs(d).max()), "sign_changes": int(np.sum(signs[1:] != signs[:-1])),
            "mean_d_left": float(dl.mean()), "max_wall_asym": float(np.abs(dl - dr).max())}


# Each comparison a rule makes: (the fact, compared by its magnitude, the operator, the threshold). The rules below,
# and the compare reasoning's brackets, are made of these, so each threshold is written once.
ATOMS: dict[str, tuple[str, bool, str, float]] = {
    "s_still": ("mean_s_speed", True, "<", 0.1), "d_still": ("mean_d_speed", True, "<", 0.1),
    "negative": ("mean_s_speed", False, "<", 0), "forward": ("mean_s_speed", False, ">", 0.1),
    "changes": ("sign_changes", False, ">", 1), "swing": ("max_abs_d", False, ">=", 0.3),
    "left": ("mean_d_left", False, "<", 0.4), "asym": ("max_wall_asym", False, "<=", 0.3),
    "fast": ("mean_s_speed", False, ">", 3), "offset": ("mean_d", True, "<=", 0.3),
}
_OPS = {"<": float.__lt__, "<=": float.__le__, ">": float.__gt__, ">=": float.__ge__}
_NOT = {"<": ">=", "<=": ">", ">": "<=", ">=": "<"}


def holds(atom: str, f: dict) -> bool:
    """Whether comparison ``atom`` (a key of ATOMS) holds for the named numbers ``f``."""
    name, magnitude, op, threshold = ATOMS[atom]
    x = float(f[name])
    return _OPS[op](abs(x) if magnitude else x, float(threshold))


def facts(window: dict) -> dict:
    """What the rules decide on: :func:`features` with the reversing flag and whether the car moves."""
    f = features(window)
    f["reversing"] = bool(window.get("reversing", False))
    f["moving"] = not (holds("s_still", f) and holds("d_still", f))
    return f


def decide(key: str, f: dict) -> bool:
    """Instruction ``key``'s rule on named numbers (those of :func:`facts`; a rule reads only its own, so the numbers
    a judge's reasoning states can be decided on too, see robotxr1_cli.eval.reasoning)."""
    a = lambda atom: holds(atom, f)  # noqa: E731
    rules = {
        "stopped": lambda: a("s_still") and a("d_still"),
        "reversing": lambda: a("negative") or bool(f["reversing"]),
        "forward": lambda: a("forward"),
        "oscillating": lambda: a("changes") and a("swing"),
        "left_wall": lambda: bool(f["moving"]) and a("left"),
        "centerline": lambda: bool(f["moving"]) and a("asym"),
        "fast": lambda: a("fast"),
        "raceline": lambda: bool(f["moving"]) and a("offset"),
    }
    return bool(rules[key]())


def labels(window: dict) -> dict[str, bool]:
    """All eight labels of a window (keys of INSTRUCTIONS)."""
    f = facts(window)
    return {k: decide(k, f) for k in INSTRUCTIONS}


RULES: dict[str, str] = {  # each instruction's rule in words (the label rules above)
    "stopped": "standing still needs both below 0.1 m/s in magnitude",
    "reversing": "reversing needs a negative mean s_speed or the flag",
    "forward": "driving forward needs more than 0.1 m/s",
    "oscillating": "oscillating needs more than one sign change and |d| of at least 0.3 m",
    "left_wall": "close to the left wall needs a mean d_left below 0.4 m while moving",
    "centerline": "the centerline needs at most 0.3 m at every sample while moving",
    "fast": "faster than 3 m/s needs a mean above 3",
    "raceline": "the racing line needs |mean d| of at most 0.3 m while moving",
}
RULE_ONLY: dict[str, str] = {  # the rules with what they read named, for reasoning that quotes no number
    "stopped": "Standing still needs a mean s_speed and a mean d_speed both below 0.1 m/s in magnitude.",
    "reversing": "Reversing needs a negative mean s_speed or the reversing flag.",
    "forward": "Driving forward needs a mean s_speed above 0.1 m/s.",
    "oscillating": "Oscillating needs d to change sign more than once and |d| of at least 0.3 m.",
    "left_wall": "Close to the left wall needs a mean d_left below 0.4 m while moving.",
    "centerline": "The centerline needs |d_left - d_right| of at most 0.3 m at every sample while moving.",
    "fast": "Faster than 3 m/s needs a mean s_speed above 3 m/s.",
    "raceline": "The racing line needs |mean d| of at most 0.3 m while moving.",
}
COLUMNS: dict[str, tuple[str, ...]] = {  # the columns each rule reads
    "stopped": ("s_speed", "d_speed"), "reversing": ("s_speed",), "forward": ("s_speed",), "oscillating": ("d",),
    "left_wall": ("d_left",), "centerline": ("d_left", "d_right"), "fast": ("s_speed",), "raceline": ("d",),
}
REASONING = ("rules", "columns", "rule-only", "compare")  # how the rules' SFT answers reason (decision_answer)


def explain(window: dict, key: str, style: str = "rules") -> tuple[str, bool]:
    """Reasoning for one instruction: (text, label). ``rules``: the numbers the rule computes (means, largest
    values) and the rule; ``columns``: the same after the column values it reads, one per sample, copied from the
    table; ``rule-only``: the rule alone, no number (a judge then reads the table for its answer directly);
    ``compare``: the numbers of ``rules``, each followed by its side of the rule's threshold in brackets, then
    whether the rule holds, in place of the rule's wording: each step of the verdict then sits next to what it
    reads (eval.reasoning found the ``rules`` judges stating the right numbers, then answering the instruction's
    base rate)."""
    if style not in REASONING:
        raise ValueError(f"reasoning style '{style}': use one of {', '.join(REASONING)}")
    f = facts(window)
    lab = decide(key, f)
    if style == "rule-only":
        return RULE_ONLY[key], lab
    ms, md = f["mean_s_speed"], f["mean_d_speed"]
    mv = "moving" if f["moving"] else "not moving"
    side = {} if style != "compare" else _sides(f)
    b = lambda name: f" ({side[name]})" if name in side else ""  # noqa: E731
    texts = {
        "stopped": f"The mean s_speed is {ms:.2f} m/s{b('s_still')} and the mean d_speed is {md:.2f} m/s{b('d_still')}",
        "reversing": f"The mean s_speed is {ms:.2f} m/s{b('negative')} and the reversing flag is {f['reversing']}",
        "forward": f"The mean s_speed is {ms:.2f} m/s{b('forward')}",
        "oscillating": (f"d changes sign {f['sign_changes']} times{b('changes')} and the largest |d| is "
                        f"{f['max_abs_d']:.2f} m{b('swing')}"),
        "left_wall": f"The mean d_left is {f['mean_d_left']:.2f} m{b('left')} and the car is {mv}",
        "centerline": f"The largest |d_left - d_right| is {f['max_wall_asym']:.2f} m{b('asym')} and the car is {mv}",
        "fast": f"The mean s_speed is {ms:.2f} m/s{b('fast')}",
        "raceline": f"The mean d is {f['mean_d']:.2f} m{b('offset')} and the car is {mv}",
    }
    if style == "compare":  # the sides say what the rule compares; the rule itself is in the memories
        return f"{texts[key]}, so the rule {'holds' if lab else 'does not hold'}.", lab
    text = f"{texts[key]}; {RULES[key]}."
    if style == "columns":
        cols = "; ".join(f"{c}: " + ", ".join(f"{x[c]:.2f}" for x in window["samples"]) for c in COLUMNS[key])
        text = f"{cols}. {text}"
    return text, lab


def _sides(f: dict) -> dict[str, str]:
    """Each stated number's side of the threshold its rule compares it with (the ``compare`` reasoning)."""
    out = {}
    for atom, (_, magnitude, op, threshold) in ATOMS.items():
        out[atom] = f"{'magnitude ' if magnitude else ''}{op if holds(atom, f) else _NOT[op]} {threshold:g}"
    return out


def balance(windows: list[dict]) -> dict:
    """Per instruction: how many windows are labelled True and False."""
    return {k: {"true": sum(w["labels"][k] for w in windows), "false": sum(not w["labels"][k] for w in windows)}
            for k in INSTRUCTIONS}


def own_rate(windows: list[dict]) -> dict:
    """Per style: fraction of its windows labelled True for its own instruction."""
    out = {}
    for st in STYLES:
        ws = [w for w in windows if w["style"] == st]
        out[st] = sum(w["labels"][OWN_INSTRUCTION[st]] for w in ws) / len(ws) if ws else None
    return out


def cases(windows: list[dict]) -> list[tuple[str, str, dict, bool]]:
    """(instruction key, instruction text, window, label) for every window x instruction."""
    return [(k, text, w, bool(w["labels"][k])) for w in windows for k, text in INSTRUCTIONS.items()]


def spread(items: list, n: int | None) -> list:
    """``n`` items taken evenly over the list (so every style of a windows file stays represented)."""
    if not n or n >= len(items):
        return items
    return [items[int(i * len(items) / n)] for i in range(n)]


def read_windows(path, limit: int | None = None) -> list[dict]:
    """Labelled decision windows from a JSONL file (``rxr generate-decision-dataset``), ``limit`` spread over it."""
    ws = read_jsonl(path)
    if not ws or "labels" not in ws[0] or "samples" not in ws[0]:
        raise BadData(f"{path} holds no labelled windows; make them with `rxr generate-decision-dataset`")
    return spread(ws, limit)
