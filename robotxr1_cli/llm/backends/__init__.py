"""Text backends: chat messages in, text out. One resolver for every language-model ``--model`` spec.

The spec's kind comes from the one grammar table (``modelspec``):

- ``FILE.gguf``: llama.cpp, grammar-constrained answers (``gguf.py``);
- ``openai:MODEL[@BASE_URL]``: any OpenAI-compatible chat server (``openai_http.py``);
- ``fake:FILE.json``: scripted completions, for tests and demos (``fake.py``);
- anything else: a Hugging Face folder, hub id or alias (``hf.py``).

May import: ``llm.backends.base``, ``llm.grammar``, ``errors``, ``paths``, ``modelspec``. The
heavy libraries (torch, llama_cpp) load only when their backend is chosen.
"""

from __future__ import annotations

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.llm.backends.base import Backend, BackendOptions, GenConfig, Generation
from robotxr1_cli.modelspec import FIXED_HELP, LLM_HELP, parse_spec


def load_backend(spec: str, opts: BackendOptions | None = None) -> Backend:
    """The text backend a ``--model`` string names."""
    opts = opts or BackendOptions()
    s = parse_spec(spec)
    if not s.llm:
        raise BadConfig(f"--model '{spec}' is a fixed parameter table ({FIXED_HELP}), not a language model; "
                        f"use {LLM_HELP}")
    if s.kind.name == "fake":
        from robotxr1_cli.llm.backends.fake import FakeBackend

        return FakeBackend.from_file(s.arg)
    if s.kind.name == "openai":
        from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

        return OpenAIBackend(spec, timeout=opts.timeout)
    if s.kind.name == "gguf":
        if opts.adapter:
            raise BadConfig("--adapter applies to Hugging Face models; merge it into the GGUF with `rxr quantize --adapter`")
        from robotxr1_cli.llm.backends.gguf import GGUFBackend

        return GGUFBackend(spec, n_ctx=opts.n_ctx, grammar=opts.grammar)
    from robotxr1_cli.llm.backends.hf import HFBackend

    return HFBackend(spec, adapter=opts.adapter, device=opts.device, dtype=opts.dtype)


__all__ = ["Backend", "BackendOptions", "GenConfig", "Generation", "load_backend"]
