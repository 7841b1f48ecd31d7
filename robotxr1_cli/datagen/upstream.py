"""The paper's own SFT data as an rxr teacher: upstream's GPT-4o answers turned into rxr's prompt and answer format.

LLMxRobot distilled GPT-4o into two ShareGPT sets, shipped unmodified in ``datasets/upstream_sft/`` (Apache-2.0,
see its NOTICE):

- MPC role (``gpt_distil_mpc_dataset.json``, 150 answers): each row becomes rxr's MPC prompt for the same
  instruction (the ``**Scenario**:`` line), with rxr's retrieved memories, and the answer
  ``<reasoning>{GPT-4o's explanation}</reasoning><answer>new_mpc_params = {...}</answer>`` whose parameters are
  what rxr's parser reads from GPT-4o's dict: ``boundary_inflation`` becomes ``track_safety_margin``, names rxr's
  MPC lacks (``qadv``, ``dv_min``, ...) are dropped, values are clamped to rxr's ranges.
- Decision role (``randomized_decision_making.json``, 626 answers): upstream's own prompt (its state text and
  hints) is kept, since the window numbers behind it are not in the set; the answer ``State Recap: ... Action:
  a|b ...`` becomes ``<reasoning>{recap}</reasoning><explanation>{action}</explanation><answer>Adhering to Human:
  True|False</answer>`` (a: continue, the car adheres; b: correct, it does not).

Rows whose instruction is one of the 20 held-out B' phrasings are dropped, as for every other teacher.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from robotxr1_cli.datagen.chat import read_chat
from robotxr1_cli.env.behaviours import guess_behaviour, is_held_out
from robotxr1_cli.errors import BadConfig, BadData
from robotxr1_cli.llm.parsing import parse_mpc
from robotxr1_cli.llm.prompts import DECISION_SYSTEM, mpc_messages
from robotxr1_cli.llm.rag import retriever_for
from robotxr1_cli.params import round_for_text
from robotxr1_cli.paths import DATASETS_DIR

UPSTREAM_DIR = DATASETS_DIR / "upstream_sft"
DEFAULT_FILES = {"mpc": UPSTREAM_DIR / "gpt_distil_mpc_dataset.json",
                 "decision": UPSTREAM_DIR / "randomized_decision_making.json"}

_SCENARIO = re.compile(r"\*\*Scenario\*\*:\s*(.+)")
_EXPLANATION = re.compile(r"Explanation:\s*(.+)", re.S)
_DICT = re.compile(r"new_mpc_params\s*=\s*\{.*?\}", re.S)
_ACTION = re.compile(r"Action:\s*\**\s*(?:\(?([abAB])\b[).:]?\s*|(?=continue|correct))(.*)", re.S | re.I)
_RECAP = re.compile(r"State Recap:\s*(.+?)(?=\n\s*Action:|$)", re.S)


class UpstreamSet:
    """``--teacher upstream[:FILE]``: a ShareGPT (or rxr JSONL) set of upstream's shape for one role."""

    def __init__(self, role: str, path: str | Path | None = None):
        self.role = role
        self.path = Path(path) if path else DEFAULT_FILES[role]
        if not self.path.is_file():
            raise BadConfig(f"upstream SFT set {self.path} not found; pass --teacher upstream:FILE "
                            "(LLMxRobot's train/dataset/sft/*.json)")

    def __repr__(self) -> str:
        return f"UpstreamSet({self.role!r}, {str(self.path)!r})"


def _last(msgs: list[dict], role: str) -> str:
    found = [m["content"] for m in msgs if m["role"] == role]
    return found[-1] if found else ""


def explanation_of(answer: str) -> str:
    """GPT-4o's words around its parameter dict: the text after ``Explanation:``, else the answer without the dict."""
    m = _EXPLANATION.search(answer)
    text = m.group(1) if m else _DICT.sub("", answer)
    return " ".join(text.split())


def mpc_rows(src: UpstreamSet, rag_k: int = 5, rag_dir=None, reasoning: bool = True,
             progress=None) -> tuple[list[dict], dict]:
    """rxr MPC-role rows from upstream's MPC answers, and a card saying what was kept, changed and dropped."""
    convs = read_chat(src.path)
    items = []
    dropped = {"no_instruction": 0, "held_out": 0, "unparseable": 0}
    dropped_names: dict[str, int] = {}
    for conv in convs:
        user, answer = _last(conv["messages"], "user"), _last(conv["messages"], "assistant")
        m = _SCENARIO.search(user)
        if not m:
            dropped["no_instruction"] += 1
            continue
        instruction = m.group(1).strip()
        if is_held_out(instruction):
            dropped["held_out"] += 1
            continue
        parsed = parse_mpc(answer)
        if not parsed.params:
            dropped["unparseable"] += 1
            continue
        for change in parsed.changes:
            name = re.match(r"dropped (?:unknown parameter )?'([^']+)'", change)
            if name:
                dropped_names[name.group(1)] = dropped_names.get(name.group(1), 0) + 1
        items.append((instruction, answer, {k: round_for_text(v) for k, v in parsed.params.items()}))
    if not items:
        raise BadData(f"{src.path}: no MPC answer with a '**Scenario**:' instruction and a parameter dict")
    retr = retriever_for("mpc", rag_k, rag_dir)
    mems = retr.top_k_batch([i for i, _, _ in items], rag_k) if retr else [[] for _ in items]
    rows: list[dict[str, Any]] = []
    for n, ((instruction, answer, params), mem) in enumerate(zip(items, mems)):
        body = ", ".join(f"'{k}': {v:g}" for k, v in params.items())
        text = f"<answer>new_mpc_params = {{{body}}}</answer>"
        if reasoning:
            text = f"<reasoning>{explanation_of(answer)}</reasoning>\n{text}"
        try:
            behaviour, ref = guess_behaviour(instruction)
        except BadConfig:  # "finish a lap fast", "drive safely", "below 10 km/h": none of rxr's four metrics
            behaviour, ref = None, None
        rows.append({"messages": mpc_messages(instruction, mem) + [{"role": "assistant", "content": text}],
                     "role": "mpc", "behaviour": behaviour, "reference": ref, "params": params})
        if progress:
            progress(n + 1, len(items))
    per: dict[str, int] = {}
    for r in rows:
        per[r["behaviour"] or "other"] = per.get(r["behaviour"] or "other", 0) + 1
    card = {"role": "mpc", "rows": len(rows), "source": str(src.path), "rag_k": rag_k, "reasoning": reasoning,
            "per_behaviour": per, "distinct_instructions": len({i for i, _, _ in items}), "dropped": dropped,
            "names_dropped": dropped_names,
            "held_out": "the 20 B' phrasings (checked after normalising case and punctuation)"}
    return rows, card


def decision_answer_of(answer: str) -> tuple[str, bool] | None:
    """rxr's decision answer for one of upstream's ``State Recap / Action: a|b`` answers; None if it has no action."""
    m = _ACTION.search(answer)
    if not m:
        return None
    letter = m.group(1) or ("a" if m.group(2).lower().startswith("continue") else "b")
    adheres = letter.lower() == "a"
    recap = _RECAP.search(answer)
    why = " ".join((recap.group(1) if recap else answer[:m.start()]).split())
    action = " ".join(m.group(2).strip(" *").split()) or ("Continue." if adheres else "Correct.")
    return (f"<reasoning>{why}</reasoning>\n<explanation>{action}</explanation>\n"
            f"<answer>Adhering to Human: {adheres}</answer>"), adheres


def decision_rows(src: UpstreamSet, progress=None) -> tuple[list[dict], dict]:
    """rxr decision-role rows from upstream's decision answers (upstream's prompts kept), and a card."""
    convs = read_chat(src.path)
    rows: list[dict[str, Any]] = []
    dropped = {"no_action": 0}
    for n, conv in enumerate(convs):
        msgs = conv["messages"]
        got = decision_answer_of(_last(msgs, "assistant"))
        if got is None:
            dropped["no_action"] += 1
            continue
        text, label = got
        system = _last(msgs, "system") or DECISION_SYSTEM
        rows.append({"messages": [{"role": "system", "content": system}, {"role": "user", "content": _last(msgs, "user")},
                                  {"role": "assistant", "content": text}],
                     "role": "decision", "instruction": None, "window_id": None, "label": label})
        if progress:
            progress(n + 1, len(convs))
    if not rows:
        raise BadData(f"{src.path}: no decision answer with an 'Action: a' or 'Action: b' line")
    card = {"role": "decision", "rows": len(rows), "source": str(src.path), "prompts": "upstream's own",
            "true": sum(r["label"] for r in rows), "false": sum(not r["label"] for r in rows), "dropped": dropped}
    return rows, card
