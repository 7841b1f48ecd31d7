"""The one small interface every language-model backend implements.

``generate`` takes a batch of chat conversations and returns one
``Generation`` per conversation: the text, token counts and wall time.
``role`` ('mpc' or 'decision') lets a backend constrain the answer (GGUF
grammar); others ignore it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Callable, Protocol, Sequence

from robotxr1_cli.errors import BadConfig

Messages = list[dict]


def env_threads() -> int | None:
    """``$RXR_THREADS`` as a positive thread count, or None when unset: llama.cpp's and torch's threads alike.

    Another thread count splits the float sums another way, as another CPU does: the runs that check a result
    against the machine it came from set it."""
    env = os.environ.get("RXR_THREADS", "")
    return int(env) if env.isdigit() and int(env) > 0 else None


@dataclass
class Generation:
    """One completion: its text, prompt and completion token counts, wall time (s), and why it ended."""

    text: str
    prompt_tokens: int
    completion_tokens: int
    seconds: float
    finish_reason: str = "stop"


@dataclass
class GenConfig:
    """How one call generates: token budget, sampling (temperature 0 is greedy), seed, answer grammar, streaming."""

    max_new_tokens: int = 512
    temperature: float = 0.0  # 0: greedy
    top_p: float = 1.0
    seed: int = 0
    role: str | None = None  # 'mpc' | 'decision' | None: what answer grammar applies
    grammar: bool = True  # GGUF only: constrain the answer
    # streaming (one conversation): called with each new piece of text as it is decoded; return False to stop
    # (a client that went away). The pieces add up to the Generation's text.
    on_text: Callable[[str], bool] | None = None


class TextStream:
    """Turns "the text so far" into new pieces for ``GenConfig.on_text``, holding back what may still change.

    ``hold`` characters at the end stay back while a stop string could be forming; a trailing U+FFFD
    (an incomplete UTF-8 sequence) stays back until it completes. ``stopped`` turns True once the
    receiver asked to stop.
    """

    def __init__(self, on_text: Callable[[str], bool] | None, prefix: str = ""):
        self.on_text, self.prefix, self.sent, self.stopped = on_text, prefix, 0, False

    def push(self, text: str, hold: int = 0, final: bool = False) -> bool:
        """Send what is new in ``prefix + text``; False when the receiver asked to stop."""
        if self.on_text is None or self.stopped:
            return not self.stopped
        full = self.prefix + text
        upto = len(full) if final else max(self.sent, len(full) - hold)
        if not final:
            while upto > self.sent and full[upto - 1] == "\ufffd":
                upto -= 1
        if upto > self.sent:
            piece, self.sent = full[self.sent:upto], upto
            if self.on_text(piece) is False:
                self.stopped = True
        return not self.stopped


class Backend(Protocol):
    """What every language-model backend provides: a name, batched chat generation, and ``close``."""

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
