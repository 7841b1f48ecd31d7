"""What each trainer learns from, as Hugging Face datasets.

- SFT: conversations (rxr chat JSONL or upstream ShareGPT) as prompt /
  completion pairs, so the loss falls on the assistant's answer only.
- grpo-mpc: the MPC prompts of B (Circle's four instructions) plus generated
  phrasings of the four behaviours, never a B' phrasing. Two of B's four
  ("Drive on the centerline", "Drive smoothly") are also B' phrasings in the
  paper's sets; they are left out so that B' stays unseen. Each row carries
  its behaviour, requested speed and track as columns for the driving
  reward; with several training tracks every prompt appears once per track.
- grpo-decision: labelled windows x the eight instructions, each row with
  its rule label.
"""

from __future__ import annotations

import random

from robotxr1_cli.datagen.chat import read_chat
from robotxr1_cli.datagen.labels import INSTRUCTIONS, read_windows
from robotxr1_cli.datagen.sft import phrasings
from robotxr1_cli.env.behaviours import BEHAVIOURS, default_reference, is_held_out, load_set
from robotxr1_cli.errors import BadData
from robotxr1_cli.llm.prompts import decision_messages
from robotxr1_cli.llm.rag import retriever_for
from robotxr1_cli.llm.roles import mpc_prompts


def sft_rows(paths) -> list[dict]:
    """Prompt / completion rows of the chat datasets: every message but the last as prompt, the last as completion."""
    rows = []
    for path in paths:
        for conv in read_chat(path):
            msgs = conv["messages"]
            rows.append({"prompt": msgs[:-1], "completion": [msgs[-1]]})
    if not rows:
        raise BadData("the SFT datasets hold no conversations")
    return rows


def mpc_prompt_rows(n_phrasings: int = 50, seed: int = 0, rag_k: int = 5, rag_dir=None,
                    tracks: tuple[str, ...] = ("circle",)) -> list[dict]:
    """B plus ``n_phrasings`` generated phrasings per behaviour, with memories retrieved for each, once per track."""
    items = [(p.prompt, p.behaviour, p.reference) for p in load_set("B") if not is_held_out(p.prompt)]
    rng = random.Random(seed)
    for b in BEHAVIOURS:
        for text, ref in phrasings(b, rng, n_phrasings):
            items.append((text, b, default_reference(b, ref)))
    msgs = mpc_prompts([t for t, _, _ in items], retriever_for("mpc", rag_k, rag_dir), rag_k)
    return [{"prompt": m, "instruction": t, "behaviour": b, "reference": float(r), "track": track}
            for track in tracks for m, (t, b, r) in zip(msgs, items)]


def decision_rows(path, windows: int | None = None, rag_k: int = 5, rag_dir=None, seed: int = 0) -> list[dict]:
    """One row per (window, instruction), shuffled: the decision prompt with its hints and the rule label."""
    ws = read_windows(path, windows)
    retr = retriever_for("decision", rag_k, rag_dir)
    hints = dict(zip(INSTRUCTIONS, retr.top_k_batch(list(INSTRUCTIONS.values()), rag_k))) if retr else {k: [] for k in INSTRUCTIONS}
    rows = [{"prompt": decision_messages(INSTRUCTIONS[k], w, hints[k]), "instruction": k, "window_id": w.get("id"),
             "label": bool(w["labels"][k])} for w in ws for k in INSTRUCTIONS]
    random.Random(seed).shuffle(rows)
    return rows


def to_dataset(rows: list[dict]):
    """The rows as a Hugging Face ``datasets.Dataset``."""
    from datasets import Dataset

    return Dataset.from_list(rows)
