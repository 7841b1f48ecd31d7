"""Reading a model's answer. The text is untrusted: nothing here evaluates code.

MPC role: find ``new_mpc_params = {...}`` (preferably inside ``<answer>``),
read it with a small scanner that accepts only string keys and numeric
literals, repair known aliases, clamp values into range, drop unknown names,
and report every change. Decision role: read ``Adhering to Human: True|False``.

Both parsers return a result object and never raise on model text.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from robotxr1_cli.params import ALIASES, BY_NAME, UPSTREAM_ONLY

MPC_TAGS = ("reasoning", "answer")  # the MPC role's answer: <reasoning>...</reasoning><answer>...</answer>
DECISION_TAGS = ("reasoning", "explanation", "answer")  # the decision role adds an <explanation>
MAX_TEXT = 20_000  # characters scanned per completion; longer text is cut
MAX_ENTRIES = 64

_ASSIGN = re.compile(r"new_mpc_params\s*[:=]\s*\{")
_ANSWER = re.compile(r"<answer>(.*?)(?:</answer>|$)", re.S)
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_DECISION = re.compile(r"adhering\s+to\s+human\s*:?\s*\**\s*(true|false)\b", re.I)


@dataclass
class MPCParse:
    """An MPC answer as read: parameters (None: extraction failed), the parser's changes, the error, the name score."""

    params: dict[str, float] | None  # None: extraction failure
    changes: list[str] = field(default_factory=list)  # what the parser repaired, clamped or dropped
    error: str | None = None  # why extraction failed
    name_score: float = 0.0  # upstream's name score over the dict's keys: 1 exact, 0.5 near-miss (alias, case), 0 unknown

    @property
    def ok(self) -> bool:
        return self.params is not None


@dataclass
class DecisionParse:
    """A decision answer as read: True or False (None: none found), and why not."""

    answer: bool | None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.answer is not None


def tag_counts(text: str, tag: str) -> tuple[int, int]:
    """How often ``<tag>`` and ``</tag>`` occur in ``text``: (opening, closing)."""
    return text.count(f"<{tag}>"), text.count(f"</{tag}>")


def format_score(text: str, tags: tuple[str, ...]) -> float:
    """Fraction of ``tags`` that open and close exactly once (the paper's R_fmt)."""
    return sum(tag_counts(text, t) == (1, 1) for t in tags) / len(tags)


# --------------------------------------------------------------------------- MPC


class _Scan:
    """A cursor over one ``{...}`` literal: string keys, numeric values."""

    def __init__(self, text: str, pos: int):
        self.t, self.i = text, pos

    def ws(self):
        """Skip whitespace and Python comments (GPT-4o annotates values: ``'v_max': 2.77,  # ~10 km/h``)."""
        while self.i < len(self.t):
            c = self.t[self.i]
            if c in " \t\r\n":
                self.i += 1
            elif c == "#":
                end = self.t.find("\n", self.i)
                self.i = len(self.t) if end < 0 else end + 1
            else:
                break

    def peek(self) -> str:
        """The next character after whitespace and comments ('' at the end), without consuming it."""
        self.ws()
        return self.t[self.i] if self.i < len(self.t) else ""

    def key(self) -> str | None:
        """A quoted key (stripped) or a bare name read at the cursor; None when no key stands there."""
        c = self.peek()
        if c in "'\"":
            end = self.t.find(c, self.i + 1)
            if end < 0 or end - self.i > 80 or "\n" in self.t[self.i:end]:
                return None
            k, self.i = self.t[self.i + 1:end], end + 1
            return k.strip()
        m = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,60}").match(self.t, self.i)  # bare names (JSON-ish slips)
        if m:
            self.i = m.end()
            return m.group()
        return None

    def value(self) -> tuple:
        """A number, a quoted number, or a marker of what else stood there."""
        c = self.peek()
        if c in "'\"":
            end = self.t.find(c, self.i + 1)
            if end < 0 or end - self.i > 40:
                return ("bad", "unterminated string")
            raw, self.i = self.t[self.i + 1:end].strip(), end + 1
            m = _NUMBER.fullmatch(raw)
            return ("num", float(raw), "was a quoted string") if m else ("bad", f"string {raw[:20]!r}")
        if c == "{" or c == "[" or c == "(":
            return ("bad", "nested value")
        m = _NUMBER.match(self.t, self.i)
        if m:
            self.i = m.end()
            try:
                return ("num", float(m.group()), None)
            except (ValueError, OverflowError):
                return ("bad", "not a number")
        m = re.compile(r"(?i)(nan|[+-]?inf(inity)?|true|false|none|null)\b").match(self.t, self.i)
        if m:
            self.i = m.end()
            return ("bad", f"{m.group()} is not a usable number")
        return ("bad", "not a literal")

    def skip_value(self):
        """Skip an unreadable value up to the next ',' or '}' at this depth."""
        depth = 0
        while self.i < len(self.t):
            c = self.t[self.i]
            if c in "{[(":
                depth += 1
            elif c in "}])":
                if depth == 0:
                    return
                depth -= 1
            elif c == "," and depth == 0:
                return
            self.i += 1


def _read_dict(text: str, start: int) -> tuple[list[tuple[str, tuple]], str | None, bool]:
    """Entries of the dict whose '{' is at ``start``; (entries, problem, closed)."""
    s = _Scan(text, start + 1)
    entries: list[tuple[str, tuple]] = []
    while len(entries) < MAX_ENTRIES:
        c = s.peek()
        if c == "}":
            return entries, None, True
        if c == "":
            return entries, "the dict is not closed", False
        k = s.key()
        if k is None:
            return entries, "a key is not a quoted name", False
        if s.peek() not in ":=":
            return entries, f"no ':' after key {k!r}", False
        s.i += 1
        v = s.value()
        if v[0] == "bad":
            s.skip_value()
        entries.append((k, v))
        c = s.peek()
        if c == ",":
            s.i += 1
        elif c != "}":
            return entries, "entries are not separated by ','", c != ""
    return entries, f"more than {MAX_ENTRIES} entries", False


def _canonical(key: str) -> tuple[str | None, str | None]:
    k = key.strip().strip("'\"").strip()
    if k in BY_NAME:
        return k, None
    low = k.lower()
    if low in BY_NAME:
        return low, f"renamed '{k}' to '{low}'"
    if k in ALIASES or low in ALIASES:
        name = ALIASES.get(k) or ALIASES[low]
        return name, f"renamed alias '{k}' to '{name}'"
    if low in UPSTREAM_ONLY:
        return None, f"dropped '{k}': an upstream MPC parameter ({UPSTREAM_ONLY[low]}) that this MPC does not have"
    return None, f"dropped unknown parameter '{k[:40]}'"


def parse_mpc(text: str) -> MPCParse:
    """Extract a parameter dict from a completion; never raises on its input."""
    if not isinstance(text, str):
        return MPCParse(None, error="completion is not text")
    text = text[:MAX_TEXT]
    m_ans = _ANSWER.search(text)
    regions = ([m_ans.group(1)] if m_ans else []) + [text]
    match = None
    for region in regions:
        found = list(_ASSIGN.finditer(region))
        if found:
            match, body = found[-1], region  # the last assignment is the final answer
            break
    if match is None:
        return MPCParse(None, error="no 'new_mpc_params = {...}' in the completion")
    entries, problem, closed = _read_dict(body, match.end() - 1)
    changes: list[str] = []
    if problem and not entries:
        return MPCParse(None, error=problem)
    if problem:
        changes.append(f"read a partial dict ({problem})")
    out: dict[str, float] = {}
    scores = []
    for key, v in entries:
        name, note = _canonical(key)
        scores.append(0.0 if name is None else 0.5 if note else 1.0)
        if note:
            changes.append(note)
        if name is None:
            continue
        if v[0] == "bad":
            changes.append(f"dropped '{name}': {v[1]}")
            continue
        x, how = v[1], v[2]
        if how:
            changes.append(f"'{name}' {how}")
        if not math.isfinite(x):
            changes.append(f"dropped '{name}': value is not finite")
            continue
        spec = BY_NAME[name]
        c = min(max(x, spec.low), spec.high)
        if c != x:
            changes.append(f"clamped '{name}' {x:g} -> {c:g} (range [{spec.low:g}, {spec.high:g}])")
        if name in out:
            changes.append(f"duplicate '{name}': kept the last value")
        out[name] = float(c)
    name_score = sum(scores) / len(scores) if scores else 0.0
    if not out:
        return MPCParse(None, changes, error="the dict holds no usable parameter", name_score=name_score)
    return MPCParse(out, changes, name_score=name_score)


# ----------------------------------------------------------------------- decision


def parse_decision(text: str) -> DecisionParse:
    """The last ``Adhering to Human: True|False`` in the ``<answer>`` block, else in the whole text; never raises."""
    if not isinstance(text, str):
        return DecisionParse(None, "completion is not text")
    text = text[:MAX_TEXT]
    m_ans = _ANSWER.search(text)
    for region in ([m_ans.group(1)] if m_ans else []) + [text]:
        found = _DECISION.findall(region)
        if found:
            return DecisionParse(found[-1].lower() == "true")
    return DecisionParse(None, "no 'Adhering to Human: True|False' in the completion")
