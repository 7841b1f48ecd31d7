"""The one small interface every language-model backend implements.

``generate`` takes a batch of chat conversations and returns one
``Generation`` per conversation: the text, token counts and wall time.
``role`` ('mpc' or 'decision') lets a backend constrain the answer (GGUF
grammar); others ignore it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

from robotxr1_cli.errors import BadConfig

Messages = list[dict]


@dataclass
class Generation:
    text: str
    prompt_tokens: int
    completion_tokens: int
    seconds: float
    finish_reason: str = "stop"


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


@dataclass
class BackendOptions:
    """How a backend is loaded (not how it generates: that is ``GenConfig``)."""

    adapter: str | None = None  # Hugging Face: a PEFT adapter folder
    device: str | None = None  # Hugging Face: cpu | cuda | mps (None: the best available)
    dtype: str | None = None  # Hugging Face: fp32 | fp16 | bf16 (None: by device)
    grammar: bool = True  # GGUF: constrain the answer with the role's grammar
    timeout: float = 60.0  # openai: seconds for one answer
    n_ctx: int = 4096  # GGUF: context length

    def __post_init__(self):
        if self.timeout <= 0:
            raise BadConfig(f"--timeout must be positive, got {self.timeout}")
