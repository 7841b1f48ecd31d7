"""``replay:FILE.jsonl``: the answers a language model already gave, read back from an ``--completions`` file.

``rxr eval-control --completions`` records every prompt's completion. Replaying that file scores the same
answers again without the model: under the other protocol, with ``--verify`` (the digital twin's verdicts), or
after the scoring code changed. Each prompt is matched by its behaviour and instruction text; the completion goes
through today's parser (``llm.parsing.parse_mpc``), so an answer that does not parse is an extraction failure,
as it was when the model gave it.
"""

from __future__ import annotations

from pathlib import Path

from robotxr1_cli.env.behaviours import BehaviourPrompt
from robotxr1_cli.errors import BadData
from robotxr1_cli.files import read_jsonl
from robotxr1_cli.llm.parsing import parse_mpc
from robotxr1_cli.sources.base import _Fixed


class ReplayAnswers(_Fixed):
    """The recorded completion of each prompt, parsed again; a prompt the file does not hold is a clear error."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.name = f"replay:{self.path}"
        self.answers: dict[tuple[str | None, str], str] = {}
        for i, row in enumerate(read_jsonl(self.path), 1):
            if not isinstance(row, dict) or not isinstance(row.get("instruction"), str) \
                    or not isinstance(row.get("completion"), str):
                raise BadData(f"{self.path}:{i}: not a completion record (it needs 'instruction' and 'completion'); "
                              "record one with `rxr eval-control --completions FILE.jsonl`")
            key = (row.get("behaviour"), row["instruction"].strip())
            if key in self.answers and self.answers[key] != row["completion"]:
                raise BadData(f"{self.path}:{i}: a second, different answer to '{key[1]}'; replay one run's file")
            self.answers[key] = row["completion"]
        if not self.answers:
            raise BadData(f"{self.path} holds no completions")
        # by wording alone where it is unambiguous: a model asked the same words under two behaviours is asked once
        by_text: dict[str, set[str]] = {}
        for (_, text), answer in self.answers.items():
            by_text.setdefault(text, set()).add(answer)
        self.by_text = {text: next(iter(a)) for text, a in by_text.items() if len(a) == 1}

    def params_for(self, prompt: BehaviourPrompt) -> dict | None:
        words = prompt.prompt.strip()
        text = self.answers.get((prompt.behaviour, words), self.by_text.get(words))
        if text is None:
            raise BadData(f"{self.path} has no answer to the {prompt.behaviour} prompt '{prompt.prompt}'; replay the "
                          "file recorded on this behaviour set (eval-control --prompts SET --completions FILE)")
        return parse_mpc(text).params
