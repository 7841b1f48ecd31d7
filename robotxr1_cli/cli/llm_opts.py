"""Options shared by every command that runs a language model."""

from __future__ import annotations

import typer

from robotxr1_cli.modelspec import MODEL_HELP

__all__ = ["MODEL_HELP", "make_options", "model_slug"]

ADAPTER = typer.Option(None, "--adapter", help="LoRA adapter folder for a Hugging Face model.")
RAG_K = typer.Option(5, "--rag-k", help="Memories retrieved into the prompt (0 turns retrieval off).")
RAG_DIR = typer.Option(None, "--rag-dir", help="Folder with mpc_memories.md and decision_hints.md (default: rag/).")
MAX_NEW = typer.Option(512, "--max-new-tokens", help="Token budget of one completion.")
TEMPERATURE = typer.Option(0.0, "--temperature", help="Sampling temperature; 0 decodes greedily.")
NO_GRAMMAR = typer.Option(False, "--no-grammar", help="GGUF: decode the answer without the grammar (for comparison).")
DEVICE = typer.Option(None, "--device", help="Hugging Face: cpu, cuda, mps (default: best available).")
DTYPE = typer.Option(None, "--dtype", help="Hugging Face: fp32, fp16, bf16 (default: by device).")
TIMEOUT = typer.Option(60.0, "--timeout", help="openai: seconds to wait for one answer.")


def make_options(adapter=None, rag_k=5, rag_dir=None, max_new_tokens=512, temperature=0.0, no_grammar=False,
                 device=None, dtype=None, timeout=60.0):
    """The LLMOptions built from the shared command-line option values (``no_grammar`` becomes ``grammar``)."""
    from robotxr1_cli.llm.roles import LLMOptions

    return LLMOptions(adapter=adapter, rag_k=rag_k, rag_dir=rag_dir, max_new_tokens=max_new_tokens,
                      temperature=temperature, grammar=not no_grammar, device=device, dtype=dtype, timeout=timeout)


def model_slug(spec: str) -> str:
    """A file-name-safe form of a model spec (at most 80 characters; ``model`` if nothing is left)."""
    import re

    return re.sub(r"[^A-Za-z0-9._-]+", "_", spec.replace("://", "_")).strip("_")[:80] or "model"
