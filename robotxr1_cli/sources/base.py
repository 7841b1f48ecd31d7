"""What a parameter source is: a batch of behaviour prompts in, one parameter dict (or None) per prompt out."""

from __future__ import annotations

from typing import Protocol, Sequence

from robotxr1_cli.env.behaviours import BehaviourPrompt


class ParamSource(Protocol):
    name: str

    def params_for_batch(self, prompts: Sequence[BehaviourPrompt]) -> list[dict | None]: ...


class _Fixed:
    """A source that answers each prompt alone, without a model call."""

    name = "fixed"

    def params_for(self, prompt: BehaviourPrompt) -> dict | None:
        raise NotImplementedError

    def params_for_batch(self, prompts: Sequence[BehaviourPrompt]) -> list[dict | None]:
        return [self.params_for(p) for p in prompts]
