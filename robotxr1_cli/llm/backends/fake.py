"""A scripted text backend: the LLM layer's logic tested without torch or llama.cpp.

``fake:FILE.json`` answers from a script. The file holds either a list of
completions, returned in turn (cycling), or an object::

    {"rules": [{"match": "revers", "text": "<answer>new_mpc_params = {'v_max': -1}</answer>"}],
     "default": "<answer>new_mpc_params = {}</answer>"}

where the first rule whose regular expression matches the conversation's
last user message answers, and ``default`` answers the rest. Token counts
are whitespace words; nothing is sampled, so every answer is deterministic.
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Callable, Sequence

from robotxr1_cli.errors import BackendError, BadConfig
from robotxr1_cli.files import read_config_file
from robotxr1_cli.llm.backends.base import GenConfig, Generation, Messages, TextStream


class FakeBackend:
    """A scripted backend: completions in turn from a list, by regex rules, or from a function of the messages."""

    def __init__(self, script: list[str] | dict | Callable[[Messages], str], name: str = "fake", delay_s: float = 0.0):
        self.name = name
        self.delay_s = delay_s  # per streamed word: a slow model, for server tests
        self.calls: list[Messages] = []
        self._i = 0
        if callable(script):
            self._fn = script
        elif isinstance(script, list):
            if not script or not all(isinstance(x, str) for x in script):
                raise BadConfig(f"{name}: a script list must hold at least one completion string")
            self._fn = self._cycle(script)
        elif isinstance(script, dict):
            self._fn = self._rules(script)
        else:
            raise BadConfig(f"{name}: a script is a list of completions or an object with 'rules' and 'default'")

    @classmethod
    def from_file(cls, path: str | Path) -> FakeBackend:
        """A FakeBackend scripted by a JSON file: a list of completions, or an object of rules and a default."""
        path = Path(path)
        script = read_config_file(path, "fake backend script", fmt="json")
        return cls(script, name=f"fake:{path}")

    def _cycle(self, texts: list[str]):
        def fn(_messages):
            text = texts[self._i % len(texts)]
            self._i += 1
            return text
        return fn

    def _rules(self, script: dict):
        try:
            rules = [(re.compile(r["match"], re.I), str(r["text"])) for r in script.get("rules", [])]
        except (KeyError, TypeError, re.error) as e:
            raise BadConfig(f"{self.name}: each rule needs 'match' (a regular expression) and 'text' ({e})") from None
        default = script.get("default")

        def fn(messages):
            last = next((m["content"] for m in reversed(messages) if m.get("role") == "user"), "")
            for rx, text in rules:
                if rx.search(last):
                    return text
            if default is None:
                raise BackendError(f"{self.name}: no rule matches and the script has no 'default'")
            return str(default)
        return fn

    def generate(self, batch: Sequence[Messages], cfg: GenConfig) -> list[Generation]:
        """The scripted answer to each conversation, cut to ``max_new_tokens`` words; streamed word by word if asked."""
        out = []
        for messages in batch:
            t0 = time.perf_counter()
            self.calls.append(messages)
            words = self._fn(messages).split(" ")
            finish = "length" if len(words) > cfg.max_new_tokens else "stop"
            text = " ".join(words[: cfg.max_new_tokens])
            if cfg.on_text is not None:  # streamed word by word, as a model decodes token by token
                stream = TextStream(cfg.on_text)
                for i in range(1, min(len(words), cfg.max_new_tokens) + 1):
                    if not stream.push(" ".join(words[:i])):
                        finish, text = "cancelled", " ".join(words[:i])
                        break
                    time.sleep(self.delay_s)
                stream.push(text, final=True)
            prompt_tokens = sum(len(str(m.get("content", "")).split()) for m in messages)
            out.append(Generation(text, prompt_tokens, min(len(words), cfg.max_new_tokens),
                                  time.perf_counter() - t0, finish))
        return out

    def close(self) -> None:
        pass
