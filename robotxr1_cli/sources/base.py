"""What a parameter source is: a batch of behaviour prompts in, one parameter dict (or None) per prompt out."""

from __future__ import annotations

from typing import Protocol, Sequence

from robotxr1_cli.env.behaviours import BehaviourPrompt


class ParamSource(Protocol):
    """Anything that answers behaviour prompts with MPC parameters: a ``name`` and ``params_for_batch``."""

    name: str

    def params_for_batch(self, prompts: Sequence[BehaviourPrompt]) -> list[dict | None]: ...


class _Fixed:
    """A source that answers each prompt alone, without a model call."""

    name = "fixed"

    def params_for(self, prompt: BehaviourPrompt) -> dict | None:
        """The parameters over the defaults for one prompt (None: no answer); each fixed source defines it."""
        raise NotImplementedError

    def params_for_batch(self, prompts: Sequence[BehaviourPrompt]) -> list[dict | None]:
        """``params_for`` of each prompt in turn."""
        return [self.params_for(p) for p in prompts]
