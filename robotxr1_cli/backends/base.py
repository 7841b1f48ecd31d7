"""The one small interface every language-model backend implements.

``generate`` takes a batch of chat conversations and returns one
``Generation`` per conversation: the text, token counts and wall time.
``role`` ('mpc' or 'decision') lets a backend constrain the answer (GGUF
grammar); others ignore it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Protocol, Sequence

Messages = list[dict]


@dataclass
class Generation:
    text: str
    prompt_tokens: int
    completion_tokens: int
    seconds: float
    finish_reason: str = "stop"

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class GenConfig:
    max_new_tokens: int = 512
    temperature: float = 0.0  # 0: greedy
    top_p: float = 1.0
    seed: int = 0
    role: str | None = None  # 'mpc' | 'decision' | None: what answer grammar applies
    grammar: bool = True  # GGUF only: constrain the answer


class Backend(Protocol):
    name: str

    def generate(self, batch: Sequence[Messages], cfg: GenConfig) -> list[Generation]: ...

    def close(self) -> None: ...
