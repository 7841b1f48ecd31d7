"""Chat datasets for SFT: rxr's own JSONL and the ShareGPT JSON of the upstream sets.

Both are read into one shape, a list of ``{"messages": [{"role", "content"}, ...]}``:

- rxr JSONL: one object per line with ``messages`` (OpenAI chat roles);
- ShareGPT JSON: a list of objects with ``conversations`` of ``{"from", "value"}``
  where ``from`` is human / gpt / system (the upstream LLMxRobot distillation sets).
"""

from __future__ import annotations

import json
from pathlib import Path

from robotxr1_cli.errors import BadData

SHAREGPT_ROLES = {"human": "user", "user": "user", "gpt": "assistant", "assistant": "assistant", "system": "system",
                  "chatgpt": "assistant", "bing": "assistant", "bard": "assistant"}


def _check(msgs, where: str) -> list[dict]:
    if not isinstance(msgs, list) or not msgs:
        raise BadData(f"{where}: a conversation must be a non-empty list of messages")
    out = []
    for m in msgs:
        if not isinstance(m, dict) or not isinstance(m.get("content"), str) or m.get("role") not in ("system", "user", "assistant"):
            raise BadData(f"{where}: each message needs role system|user|assistant and string content")
        out.append({"role": m["role"], "content": m["content"]})
    if out[-1]["role"] != "assistant":
        raise BadData(f"{where}: the last message must be the assistant's answer (what SFT learns)")
    return out


def from_sharegpt(item: dict, where: str) -> list[dict]:
    """The checked chat messages of one ShareGPT item, its ``from`` roles mapped to system / user / assistant."""
    conv = item.get("conversations")
    if not isinstance(conv, list):
        raise BadData(f"{where}: ShareGPT items need a 'conversations' list")
    msgs = []
    for m in conv:
        role = SHAREGPT_ROLES.get(str(m.get("from", "")).lower()) if isinstance(m, dict) else None
        if role is None or not isinstance(m.get("value"), str):
            raise BadData(f"{where}: ShareGPT messages need 'from' (human/gpt/system) and a string 'value'")
        msgs.append({"role": role, "content": m["value"]})
    return _check(msgs, where)


def read_chat(path: str | Path) -> list[dict]:
    """Conversations from an rxr JSONL or a ShareGPT JSON file; clear errors on anything else."""
    path = Path(path)
    if not path.is_file():
        raise BadData(f"dataset {path} not found")
    text = path.read_text(encoding="utf-8")
    stripped = text.lstrip()
    if stripped.startswith("["):
        try:
            items = json.loads(text)
        except json.JSONDecodeError as e:
            raise BadData(f"{path} is not valid JSON ({e.msg} at line {e.lineno})") from None
        return [{"messages": from_sharegpt(x, f"{path}[{i}]") if "conversations" in x
                 else _check(x.get("messages"), f"{path}[{i}]")} for i, x in enumerate(items)]
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            x = json.loads(line)
        except json.JSONDecodeError as e:
            raise BadData(f"{path}:{i} is not valid JSON ({e.msg}); expected one chat object per line") from None
        msgs = from_sharegpt(x, f"{path}:{i}") if "conversations" in x else _check(x.get("messages"), f"{path}:{i}")
        out.append({"messages": msgs, **{k: v for k, v in x.items() if k not in ("messages", "conversations")}})
    if not out:
        raise BadData(f"{path} holds no conversations")
    return out
