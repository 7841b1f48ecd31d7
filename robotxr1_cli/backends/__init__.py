"""Backends turn instructions into MPC parameters, chosen by one ``--model`` string.

- ``default``: the paper's default parameters (the baseline);
- ``params:FILE.json``: a hand-written parameter table per behaviour;
- ``oracle[:FILE.json]``: the best parameters found by ``rxr oracle`` (the ceiling);
- ``FILE.gguf``: llama.cpp, grammar-constrained answers;
- ``openai:MODEL[@BASE_URL]``: any OpenAI-compatible chat server;
- anything else: a Hugging Face model folder, hub id, or alias (qwen2.5-1.5b, -3b, -7b).
"""

from __future__ import annotations


def resolve_model(spec: str, opts=None, track: str = "grand_tour"):
    """The parameter source for ``spec``; language models come wrapped in an MPCTuner."""
    from robotxr1_cli.backends.fixed import resolve_fixed
    from robotxr1_cli.llm import MPCTuner, is_llm_spec, load_backend

    if not is_llm_spec(spec):
        return resolve_fixed(spec, track)
    return MPCTuner(load_backend(spec, opts), opts) if opts else MPCTuner(load_backend(spec))


__all__ = ["resolve_model"]
