"""The ``--model`` grammar, in one table: what a spec string names, how it is written, whether it is a language model.

Every reader of a spec goes through ``parse_spec``: the backend loader (``llm.backends.load_backend``),
the fixed parameter sources (``sources.resolve_fixed``), the help text of every ``--model`` option
(``MODEL_HELP``) and the commands that need a language model (``require_llm``). Parsing only reads the
string; nothing is loaded or opened here.
"""

from __future__ import annotations

from dataclasses import dataclass

from robotxr1_cli.errors import BadConfig


@dataclass(frozen=True)
class SpecKind:
    """One kind of ``--model`` spec: name, syntax in help text, whether it is a language model, how it is matched."""

    name: str
    syntax: str  # as the help text shows it
    llm: bool  # a language model (text in, text out) rather than a fixed parameter table
    prefix: str = ""  # "params:" (the argument follows it); "" for kinds matched otherwise
    bare: tuple[str, ...] = ()  # whole specs that name this kind without an argument ("default", "oracle")


# Order matters: the first kind that matches wins; "hf" takes whatever is left (a folder, hub id or alias).
KINDS: tuple[SpecKind, ...] = (
    SpecKind("default", "default", llm=False, bare=("default",)),
    SpecKind("params", "params:FILE.json", llm=False, prefix="params:"),
    SpecKind("oracle", "oracle[:FILE.json]", llm=False, prefix="oracle:", bare=("oracle",)),
    SpecKind("memories", "memories[:varied]", llm=False, bare=("memories", "memories:varied")),
    SpecKind("replay", "replay:COMPLETIONS.jsonl", llm=False, prefix="replay:"),
    SpecKind("fake", "fake:SCRIPT.json", llm=True, prefix="fake:"),
    SpecKind("openai", "openai:MODEL[@BASE_URL]", llm=True, prefix="openai:"),
    SpecKind("gguf", "FILE.gguf", llm=True),
    SpecKind("hf", "a Hugging Face folder, hub id or alias (qwen2.5-1.5b, qwen2.5-3b, qwen2.5-7b; offline: smollm2-135m, and smollm2-135m-driver, the trained driver rxr ships)", llm=True),
)
BY_KIND = {k.name: k for k in KINDS}

MODEL_HELP = "Parameter source: " + " | ".join(k.syntax for k in KINDS) + "."
LLM_HELP = "FILE.gguf, openai:MODEL[@URL] or a Hugging Face model"
FIXED_HELP = ", ".join(k.syntax for k in KINDS if not k.llm)


@dataclass(frozen=True)
class ModelSpec:
    """A parsed ``--model`` spec: its kind, the argument after the prefix, and the text as written."""

    kind: SpecKind
    arg: str  # what follows the prefix (a path, a model name), or the whole spec for gguf and hf
    text: str  # the spec as written

    @property
    def llm(self) -> bool:
        return self.kind.llm


def parse_spec(spec: str) -> ModelSpec:
    """What a ``--model`` string names (never fails: anything unmatched is a Hugging Face model)."""
    for k in KINDS:
        if spec in k.bare:
            return ModelSpec(k, spec.partition(":")[2], spec)
        if k.prefix and spec.startswith(k.prefix):
            return ModelSpec(k, spec[len(k.prefix):], spec)
    kind = BY_KIND["gguf"] if spec.endswith(".gguf") else BY_KIND["hf"]
    return ModelSpec(kind, spec, spec)


def is_llm_spec(spec: str) -> bool:
    """True when ``spec`` names a language model rather than a fixed table."""
    return parse_spec(spec).llm


def require_llm(spec: str, what: str, kinds: tuple[str, ...] = ("gguf", "openai", "fake", "hf")) -> ModelSpec:
    """The parsed spec, or a one-line error saying that ``what`` needs a language model (of ``kinds``)."""
    s = parse_spec(spec)
    if s.kind.name not in kinds:
        allowed = " or ".join(BY_KIND[k].syntax.split(" (")[0] for k in kinds if k != "fake")
        got = "a fixed parameter table" if not s.llm else f"a {s.kind.name} model"
        raise BadConfig(f"{what} needs a language model: {allowed} (--model '{spec}' is {got})")
    return s
