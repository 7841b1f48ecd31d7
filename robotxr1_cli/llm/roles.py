"""A language model in the loop: prompt -> backend -> parse, for both roles.

``MPCTuner`` turns driving instructions into MPC parameters (what
eval-control, ask and GRPO use); ``DecisionJudge`` says whether a state window
follows an instruction (eval-decision). Both keep a record of every
completion with what the parser made of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.files import write_jsonl
from robotxr1_cli.llm.backends.base import Backend, BackendOptions, GenConfig
from robotxr1_cli.llm.parsing import DECISION_TAGS, MPC_TAGS, format_score, parse_decision, parse_mpc
from robotxr1_cli.llm.prompts import decision_messages, mpc_messages
from robotxr1_cli.llm.rag import Retriever, retriever_for


@dataclass
class LLMOptions(BackendOptions):
    """How a language model is loaded and asked: backend options plus retrieval and decoding."""

    rag_k: int = 5
    rag_dir: str | None = None
    max_new_tokens: int = 512
    temperature: float = 0.0

    def __post_init__(self):
        super().__post_init__()
        if self.rag_k < 0:
            raise BadConfig(f"--rag-k must be 0 (off) or more, got {self.rag_k}")
        if self.max_new_tokens < 1:
            raise BadConfig(f"--max-new-tokens must be positive, got {self.max_new_tokens}")
        if self.temperature < 0:
            raise BadConfig(f"--temperature must be >= 0, got {self.temperature}")


def mpc_prompts(instructions: Sequence[str], retriever=None, k: int = 5) -> list[list[dict]]:
    """MPC-role chat messages for each instruction, with its top-k memories when a retriever is given."""
    mems = retriever.top_k_batch(list(instructions), k) if retriever and k > 0 else [[] for _ in instructions]
    return [mpc_messages(i, m) for i, m in zip(instructions, mems)]


@dataclass
class _Role:
    """A backend in one role: its retriever, generation settings and the record of every completion."""

    backend: Backend
    opts: LLMOptions = field(default_factory=LLMOptions)
    retriever: Retriever | None = None
    records: list[dict] = field(default_factory=list)
    role = ""

    def __post_init__(self):
        if self.retriever is None:
            self.retriever = retriever_for(self.role, self.opts.rag_k, self.opts.rag_dir)
        self.name = self.backend.name

    def gen_config(self) -> GenConfig:
        """The GenConfig of this role's calls: the options' token budget, temperature and grammar, and the role."""
        return GenConfig(max_new_tokens=self.opts.max_new_tokens, temperature=self.opts.temperature, role=self.role,
                         grammar=self.opts.grammar)


@dataclass
class MPCTuner(_Role):
    """A backend in the MPC role: driving instructions in, parsed MPC parameters out (cached per prompt text)."""

    role = "mpc"

    def __post_init__(self):
        super().__post_init__()
        self._cache: dict[str, dict | None] = {}

    def messages(self, instructions: Sequence[str]) -> list[list[dict]]:
        """The MPC-role chats of the instructions, with their retrieved memories."""
        return mpc_prompts(instructions, self.retriever, self.opts.rag_k)

    def ask_many(self, instructions: Sequence[str], extra: Sequence[dict] | None = None) -> list[dict]:
        """Ask once per instruction; one record per completion (text, parsed parameters, changes, tokens, time).

        Records are also kept in ``records``; ``extra`` holds fields merged into each instruction's record.
        """
        msgs = self.messages(instructions)
        gens = self.backend.generate(msgs, self.gen_config())
        out = []
        for k, (ins, m, g) in enumerate(zip(instructions, msgs, gens)):
            p = parse_mpc(g.text)
            rec = {"instruction": ins, **(extra[k] if extra else {}), "completion": g.text, "params": p.params,
                   "changes": p.changes, "error": p.error, "format_score": format_score(g.text, MPC_TAGS),
                   "prompt_tokens": g.prompt_tokens, "completion_tokens": g.completion_tokens,
                   "seconds": round(g.seconds, 4), "finish_reason": g.finish_reason, "messages": m}
            self.records.append(rec)
            out.append(rec)
        return out

    def ask(self, instruction: str) -> dict:
        """The record of one instruction's completion (see ``ask_many``)."""
        return self.ask_many([instruction])[0]

    # the ParamSource interface (sources.py): what eval-control, the oracle teacher and GRPO's evaluation use
    def params_for_batch(self, prompts) -> list[dict | None]:
        """Parsed parameters per behaviour prompt (None: extraction failed); only uncached prompts are asked."""
        todo = [p for p in prompts if p.prompt not in self._cache]
        if todo:
            recs = self.ask_many([p.prompt for p in todo],
                                 [{"behaviour": p.behaviour, "reference": p.reference} for p in todo])
            for p, r in zip(todo, recs):
                self._cache[p.prompt] = r["params"]
        return [self._cache[p.prompt] for p in prompts]

    def params_for(self, prompt) -> dict | None:
        return self.params_for_batch([prompt])[0]


@dataclass
class DecisionJudge(_Role):
    """A backend in the decision role: does a state window follow an instruction?"""

    role = "decision"

    def judge_many(self, cases: Sequence[tuple[str, dict]], batch: int = 16, progress=None) -> list[bool | None]:
        """True or False per (instruction, window) case, None where nothing parsed; ``batch`` cases per call.

        Each completion is kept in ``records``; ``progress(done, total)`` is called after each batch.
        """
        cfg = self.gen_config()
        answers: list[bool | None] = []
        for i in range(0, len(cases), batch):
            chunk = cases[i:i + batch]
            hints = (self.retriever.top_k_batch([ins for ins, _ in chunk], self.opts.rag_k) if self.retriever
                     else [[] for _ in chunk])
            msgs = [decision_messages(ins, w, h) for (ins, w), h in zip(chunk, hints)]
            for (ins, w), g in zip(chunk, self.backend.generate(msgs, cfg)):
                p = parse_decision(g.text)
                answers.append(p.answer)
                self.records.append({"instruction": ins, "window_id": w.get("id"), "completion": g.text,
                                     "answer": p.answer, "error": p.error,
                                     "format_score": format_score(g.text, DECISION_TAGS),
                                     "prompt_tokens": g.prompt_tokens, "completion_tokens": g.completion_tokens,
                                     "seconds": round(g.seconds, 4)})
            if progress:
                progress(len(answers), len(cases))
        return answers


def write_records(path: str | Path, records: list[dict]) -> int:
    """Write completion records to ``path`` as JSON lines, atomically; returns how many were written."""
    return write_jsonl(path, records)
