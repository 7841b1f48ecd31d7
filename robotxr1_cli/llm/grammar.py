"""GBNF grammars for the answer part of a completion, built from the parameter schema.

The MPC grammar admits ``new_mpc_params = {'name': number, ...}</answer>``
with only the schema's names, and for each name only decimal numbers inside
its range (no leading zeros, at most four decimals, no exponent), so every
string it admits parses and passes the range check unchanged.
"""

from __future__ import annotations

import math

from robotxr1_cli.params import SCHEMA

FRAC = '("." [0-9] [0-9]? [0-9]? [0-9]?)?'
ZEROS = '("." "0" "0"? "0"? "0"?)?'


def _ints_below(n: int) -> str:
    """Alternatives for the integers 0 .. n-1, written without leading zeros."""
    return " | ".join(f'"{i}"' for i in range(n))


def _magnitude(hi: int) -> str:
    """Non-negative decimals in [0, hi] (hi an integer >= 0)."""
    if hi == 0:
        return f'"0" {ZEROS}'
    return f'(({_ints_below(hi)}) {FRAC}) | ("{hi}" {ZEROS})'


def number_rule(low: float, high: float) -> str:
    """GBNF for decimals in [low, high]; integer bounds, or [0, 1]-style bounds."""
    lo, hi = math.floor(low), math.ceil(high)
    if lo != low or hi != high:
        raise ValueError(f"grammar needs integer bounds, got [{low}, {high}]")
    alts = []
    if hi >= 0:
        alts.append(f"({_magnitude(hi)})")
    if lo < 0:
        alts.append(f'("-" ({_magnitude(-lo)}))')
    return " | ".join(alts)


def literal(text: str) -> str:
    """``text`` as a GBNF string literal."""
    esc = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "\\r").replace("\t", "\\t")
    return f'"{esc}"'


def _lead(lead: str) -> str:
    return f"{literal(lead)} " if lead else ""


def mpc_answer_grammar(lead: str = "") -> str:
    """Grammar of what follows ``<answer>``: the dict, then ``</answer>``.

    ``lead``: text the answer must start with (the rest of a ``<answer>`` tag that the model's
    tokens have not finished).
    """
    lines = [
        f'root ::= {_lead(lead)}ws "new_mpc_params = {{" entry more-1 "}}" ws "</answer>"',
        'ws ::= [ \\n]?',
        "entry ::= " + " | ".join(f"e-{i}" for i in range(len(SCHEMA))),
    ]
    # at most one entry per parameter, so the answer has a bounded length
    for k in range(1, len(SCHEMA)):
        nxt = f" more-{k + 1}" if k + 1 < len(SCHEMA) else ""
        lines.append(f'more-{k} ::= ("," " " entry{nxt})?')
    for i, p in enumerate(SCHEMA):
        lines.append(f"e-{i} ::= \"'{p.name}': \" n-{i}")
        lines.append(f"n-{i} ::= {number_rule(p.low, p.high)}")
    return "\n".join(lines) + "\n"


def decision_answer_grammar(lead: str = "") -> str:
    """Grammar of what follows ``<answer>`` in the decision role: ``Adhering to Human: True|False</answer>``.

    ``lead`` as in ``mpc_answer_grammar``.
    """
    return f'root ::= {_lead(lead)}ws "Adhering to Human: " ("True" | "False") ws "</answer>"\nws ::= [ \\n]?\n'
