"""GGUF models through llama-cpp-python, with grammar-constrained answers.

Generation runs in two phases: the model reasons freely until it writes
``<answer>`` (or runs out of its reasoning budget), then the answer is
decoded under a GBNF grammar built from the parameter schema (MPC role) or
the True/False shape (decision role). Every constrained answer parses, so
extraction failures cannot happen; ``grammar=False`` turns this off for
comparison.

On CPUs with AMX, llama.cpp's extra buffer types (weight repacking) crash
quantized models on prompts longer than one token (llama.cpp issue 20824);
the model is then loaded with ``use_extra_bufts = False``. Set
``RXR_LLAMA_EXTRA_BUFTS=1`` or ``0`` to force either way.
"""

from __future__ import annotations

import os
import threading
import time
from functools import lru_cache
from pathlib import Path
from typing import Sequence

from robotxr1_cli.errors import BackendError
from robotxr1_cli.llm.backends.base import GenConfig, Generation, Messages, TextStream, env_threads

ANSWER_BUDGET = 256  # most tokens the constrained answer may take
ANSWER_SHARE = 4  # ...and at least 1/4 of the whole budget stays for it, however long the reasoning runs
_PATCH_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def cpu_has_amx() -> bool:
    """Whether this CPU has AMX tiles (``amx_tile`` in /proc/cpuinfo); False where that cannot be read."""
    try:
        return "amx_tile" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


def use_extra_bufts() -> bool:
    """Whether llama.cpp may use extra buffer types: ``$RXR_LLAMA_EXTRA_BUFTS`` (0 or 1), else only without AMX."""
    env = os.environ.get("RXR_LLAMA_EXTRA_BUFTS")
    if env in ("0", "1"):
        return env == "1"
    return not cpu_has_amx()


def llm_threads() -> int:
    """llama.cpp's threads: ``$RXR_THREADS`` when set (tests running side by side), else every core."""
    return env_threads() or max(1, os.cpu_count() or 1)


def open_llama(path: str | Path, n_ctx: int = 4096, n_threads: int | None = None, seed: int = 0):
    """A ``llama_cpp.Llama`` with the AMX work-around applied to its model params."""
    try:
        import llama_cpp
        import llama_cpp.llama_cpp as lc
    except ImportError:
        raise BackendError("GGUF models need llama-cpp-python (pip install llama-cpp-python)") from None
    path = Path(path)
    if not path.is_file():
        raise BackendError(f"GGUF file {path} not found; make one with `rxr quantize`")
    extra = use_extra_bufts()
    with _PATCH_LOCK:
        orig = lc.llama_model_default_params

        def params():
            p = orig()
            p.use_extra_bufts = extra
            return p

        lc.llama_model_default_params = params
        try:
            threads = n_threads or llm_threads()  # prompt processing too (the library's default is every core)
            return llama_cpp.Llama(model_path=str(path), n_ctx=n_ctx, n_threads=threads, n_threads_batch=threads,
                                   seed=seed, verbose=False)
        except ValueError as e:
            raise BackendError(f"llama.cpp could not load {path}: {e}") from None
        finally:
            lc.llama_model_default_params = orig


def greedy_ids(llm, prompt_ids: list[int], n: int) -> list[int]:
    """``n`` greedy token ids after ``prompt_ids`` (no early stop), for conversion checks."""
    out: list[int] = []
    for t in llm.generate(prompt_ids, top_k=1, top_p=1.0, temp=0.0, repeat_penalty=1.0, reset=True):
        out.append(int(t))
        if len(out) >= n:
            break
    return out


def render_chat(template: str, messages: Messages, bos: str = "", eos: str = "") -> str:
    """The conversation rendered by a Jinja chat template in a sandbox, ending with the generation prompt."""
    from jinja2.sandbox import ImmutableSandboxedEnvironment

    env = ImmutableSandboxedEnvironment(trim_blocks=True, lstrip_blocks=True)
    return env.from_string(template).render(messages=messages, add_generation_prompt=True, bos_token=bos, eos_token=eos)



def answer_reserve(max_new: int) -> int:
    """Tokens the free reasoning phase leaves for the constrained answer, out of a budget of ``max_new``."""
    return max(1, min(ANSWER_BUDGET, max_new // ANSWER_SHARE))

class GGUFBackend:
    """A GGUF model through llama.cpp; the roles' answers are decoded under their grammar unless ``grammar`` is off."""

    def __init__(self, path: str | Path, n_ctx: int = 4096, n_threads: int | None = None, grammar: bool = True):
        self.path = Path(path)
        self.name = f"gguf:{self.path.name}" + ("" if grammar else " (no grammar)")
        self.grammar = grammar
        self.llm = open_llama(self.path, n_ctx=n_ctx, n_threads=n_threads)
        meta = self.llm.metadata
        self.template = meta.get("tokenizer.chat_template")
        if not self.template:
            raise BackendError(f"{self.path} has no tokenizer.chat_template; convert it with `rxr quantize`")
        self._grammars: dict[tuple[str, str], object] = {}

    def _grammar(self, role: str, lead: str = ""):
        """The answer grammar of ``role``, after ``lead`` (the end of ``<answer>`` not yet in the tokens)."""
        from llama_cpp import LlamaGrammar

        from robotxr1_cli.llm.grammar import decision_answer_grammar, mpc_answer_grammar

        if (role, lead) not in self._grammars:
            text = mpc_answer_grammar(lead) if role == "mpc" else decision_answer_grammar(lead)
            self._grammars[role, lead] = LlamaGrammar.from_string(text, verbose=False)
        return self._grammars[role, lead]

    def tokenize(self, text: str) -> list[int]:
        """The token ids of ``text``, special tokens parsed, without a BOS."""
        return self.llm.tokenize(text.encode("utf-8"), add_bos=False, special=True)

    def render(self, messages: Messages) -> str:
        """The conversation as prompt text, through the chat template stored in the GGUF."""
        return render_chat(self.template, messages)

    def _run(self, ids: list[int], max_tokens: int, cfg: GenConfig, stop: bytes | None = None, grammar=None,
             ignore_eos: bool = False, stream: TextStream | None = None) -> tuple[str, list[int], str]:
        """Decode up to ``max_tokens``; (text, the tokens generated, finish reason).

        Our own loop over ``Llama.generate`` so that the token budget always holds (the library's completion
        call keeps going while the text ends in an incomplete UTF-8 sequence, which an untrained model can emit
        for thousands of tokens) and stop strings are matched on bytes.
        """
        import llama_cpp.llama_cpp as lc

        llm = self.llm
        llm.set_seed(cfg.seed)
        vocab = llm._model.vocab
        greedy = cfg.temperature <= 0
        toks, buf, finish = [], b"", "length"
        for tok in llm.generate(ids, top_k=1 if greedy else 0, top_p=cfg.top_p, min_p=0.0, temp=cfg.temperature,
                                repeat_penalty=1.0, reset=True, grammar=grammar):
            if not ignore_eos and lc.llama_vocab_is_eog(vocab, tok):
                finish = "stop"
                break
            toks.append(tok)
            buf += llm.detokenize([tok], special=False)
            if stop and stop in buf[-(len(stop) + 64):]:
                buf = buf[:buf.index(stop)]
                finish = "stop"
                break
            if stream is not None and not stream.push(buf.decode("utf-8", errors="replace"), hold=len(stop or b"")):
                finish = "cancelled"
                break
            if len(toks) >= max_tokens:
                break
        return buf.decode("utf-8", errors="replace"), toks, finish

    def generate_text(self, prompt: str, cfg: GenConfig, ignore_eos: bool = False) -> Generation:
        """One completion of a rendered prompt: free reasoning up to ``<answer>``, then the answer under its grammar.

        Without a grammar (or a role) it decodes freely; ``ignore_eos`` keeps going past end-of-sequence (benchmarks).
        BackendError when the prompt leaves fewer than 8 tokens of the context.
        """
        ids = self.tokenize(prompt)
        room = self.llm.n_ctx() - len(ids)
        if room < 8:
            raise BackendError(f"prompt of {len(ids)} tokens does not fit the context of {self.llm.n_ctx()}")
        max_new = min(cfg.max_new_tokens, room)
        t = time.perf_counter()
        role = cfg.role if self.grammar and cfg.grammar and cfg.role in ("mpc", "decision") else None
        stream = TextStream(cfg.on_text) if cfg.on_text else None
        if role is None:  # unconstrained
            text, toks, finish = self._run(ids, max_new, cfg, ignore_eos=ignore_eos, stream=stream)
            if stream:
                stream.push(text, final=True)
            return Generation(text, len(ids), len(toks), time.perf_counter() - t, finish)
        reserve = answer_reserve(max_new)
        text1, toks1, finish = self._run(ids, max(1, max_new - reserve), cfg, stop=b"<answer>", stream=stream)
        n1 = len(toks1)
        if finish == "cancelled":
            return Generation(text1, len(ids), n1, time.perf_counter() - t, finish)
        raw = self.llm.detokenize(toks1, special=False)
        if finish == "stop" and b"<answer>" in raw:
            # The model wrote <answer> itself. Go on from its own tokens up to the last boundary inside the
            # tag (its tokenizer may join the tag's '>' with what follows, e.g. '>new'): a re-tokenized copy
            # splits differently, and a model this small then answers off its training distribution.
            head = raw[:raw.index(b"<answer>") + len(b"<answer>")]
            keep, upto = self._tokens_within(toks1, len(head))
            done, lead = upto.decode("utf-8", errors="replace"), head[len(upto):].decode("utf-8", errors="replace")
            ids2, n1 = ids + keep, len(keep)
        else:  # the reasoning ran out of budget (or ended): close it for the model
            text1 = text1 if text1.endswith("\n") or not text1 else text1 + "\n"
            done, lead = text1 + "<answer>", ""
            ids2 = ids + self.tokenize(done)
        if stream:
            stream.push(done, final=True)
            stream = TextStream(cfg.on_text, prefix=done)
            stream.sent = len(done)
        # the answer gets what the reasoning left of the budget (never less than the reserve)
        room2 = min(max(max_new - n1, reserve), ANSWER_BUDGET, self.llm.n_ctx() - len(ids2))
        text2, toks2, finish = self._run(ids2, room2, cfg, grammar=self._grammar(role, lead), stream=stream)
        if stream:
            stream.push(text2, final=True)
        return Generation(done + text2, len(ids), n1 + len(toks2), time.perf_counter() - t, finish)

    def _tokens_within(self, toks: list[int], limit: int) -> tuple[list[int], bytes]:
        """The longest prefix of ``toks`` whose text is at most ``limit`` bytes, and that text."""
        text = b""
        for i, tok in enumerate(toks):
            piece = self.llm.detokenize([tok], special=False)
            if len(text) + len(piece) > limit:
                return toks[:i], text
            text += piece
        return list(toks), text

    def bench_generate(self, messages: Messages, n: int) -> Generation:
        """Exactly ``n`` greedy tokens (EOS ignored), for benchmarks; no KV reuse from an earlier call."""
        self.llm.reset()
        return self.generate_text(self.render(messages), GenConfig(max_new_tokens=n), ignore_eos=True)

    def generate(self, batch: Sequence[Messages], cfg: GenConfig) -> list[Generation]:
        return [self.generate_text(self.render(m), cfg) for m in batch]

    def close(self) -> None:
        if self.llm is not None:
            self.llm.close()
            self.llm = None
