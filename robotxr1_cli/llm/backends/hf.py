"""Hugging Face transformers backend: a model directory or hub id, optional LoRA adapter.

dtype and device are chosen automatically (CUDA: bf16 where supported, else
fp16; Apple MPS: fp16; CPU: fp32). Prompts go through the model's own chat
template; batches are left-padded.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from robotxr1_cli.errors import BackendError
from robotxr1_cli.llm.backends.base import GenConfig, Generation, Messages, TextStream, env_threads
from robotxr1_cli.modelspec import KINDS

OTHER_SPECS = ", ".join(k.syntax for k in KINDS if k.name not in ("hf", "fake"))  # the --model kinds besides this one

HUB_ALIASES = {
    "qwen2.5-0.5b": "Qwen/Qwen2.5-0.5B-Instruct",
    "qwen2.5-1.5b": "Qwen/Qwen2.5-1.5B-Instruct",
    "qwen2.5-3b": "Qwen/Qwen2.5-3B-Instruct",
    "qwen2.5-7b": "Qwen/Qwen2.5-7B-Instruct",
}


def hub_id(name: str) -> str:
    """An alias (qwen2.5-3b, ...) resolved to its hub id; anything else unchanged."""
    return HUB_ALIASES.get(name.lower(), name)


def pick_device(device: str | None = None) -> str:
    """The torch device to run on: ``device`` as given (unless None or auto), else cuda, then mps, then cpu."""
    import torch

    if device and device != "auto":
        return device
    if torch.cuda.is_available():
        return "cuda"
    if getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
        return "mps"
    return "cpu"


def pick_dtype(device: str, dtype: str | None = None):
    """The torch dtype of a ``--dtype`` name, else by device: bf16 (or fp16) on CUDA, fp16 on MPS, fp32 on CPU."""
    import torch

    if dtype and dtype != "auto":
        try:
            return {"fp32": torch.float32, "float32": torch.float32, "fp16": torch.float16, "float16": torch.float16,
                    "bf16": torch.bfloat16, "bfloat16": torch.bfloat16}[dtype]
        except KeyError:
            raise BackendError(f"unknown --dtype '{dtype}'; use auto, fp32, fp16 or bf16") from None
    if device == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    if device == "mps":
        return torch.float16
    return torch.float32


def _cached(model_id: str) -> bool:
    try:
        from huggingface_hub import try_to_load_from_cache

        return isinstance(try_to_load_from_cache(model_id, "config.json"), str)
    except Exception:
        return False


def _hub_reachable(timeout: float = 3.0) -> bool:
    import socket
    from urllib.parse import urlparse

    host = urlparse(os.environ.get("HF_ENDPOINT", "https://huggingface.co")).hostname or "huggingface.co"
    try:
        socket.create_connection((host, 443), timeout=timeout).close()
        return True
    except OSError:
        return False


def load_hf(model_id: str, adapter: str | None = None, device: str | None = None, dtype: str | None = None,
            for_training: bool = False, load_in_4bit: bool = False):
    """(model, tokenizer, device) with a clear error when the weights are not reachable; ``$RXR_THREADS`` sets torch's
    CPU threads (training and generation) when given."""
    import torch
    from transformers import AutoModelForCausalLM, AutoTokenizer
    from transformers.utils import logging as hf_logging

    from robotxr1_cli.llm.pretrained import DRIVERS, PACKAGED, resolve

    if threads := env_threads():
        torch.set_num_threads(threads)
    hf_logging.disable_progress_bar()
    hf_logging.set_verbosity_error()
    model_id = resolve(hub_id(model_id), say=lambda m: print(m, file=sys.stderr))
    is_local = Path(model_id).exists()
    if not is_local and (model_id.startswith((".", "/", "~")) or model_id.count("/") != 1):
        raise BackendError(f"--model '{model_id}' is not a folder, a hub id (owner/name) or an alias "
                           f"({', '.join([*HUB_ALIASES, *PACKAGED, *DRIVERS])}); other choices: {OTHER_SPECS}")
    dev = pick_device(device)
    dt = pick_dtype(dev, dtype)
    # a hub id: use the local cache when it has the model; fail fast (no minute of retries) when the hub is unreachable
    local_only = is_local or os.environ.get("HF_HUB_OFFLINE") == "1" or _cached(model_id)
    if not local_only and not _hub_reachable():
        raise BackendError(f"cannot reach the Hugging Face hub to download '{model_id}' and it is not in the local cache. "
                           "Download it on a machine with network (huggingface-cli download ...) and pass the folder, "
                           "or build the offline tiny model with `rxr init-tiny`")
    try:
        tok = AutoTokenizer.from_pretrained(model_id, local_files_only=local_only)
        kw = {}
        if load_in_4bit:  # QLoRA: 4-bit NF4 weights, compute in the chosen dtype (CUDA + bitsandbytes, checked by the trainer)
            from transformers import BitsAndBytesConfig

            kw["quantization_config"] = BitsAndBytesConfig(load_in_4bit=True, bnb_4bit_quant_type="nf4",
                                                           bnb_4bit_compute_dtype=dt)
        # Any: a transformers model here, a PeftModel around it below (the stubs type the two apart)
        model: Any = AutoModelForCausalLM.from_pretrained(model_id, dtype=dt, local_files_only=local_only, **kw)
    except OSError as e:
        offline = os.environ.get("HF_HUB_OFFLINE") == "1"
        where = "the folder" if is_local else ("the Hugging Face hub (HF_HUB_OFFLINE=1 is set)" if offline else "the Hugging Face hub")
        raise BackendError(f"could not load '{model_id}' from {where}: {str(e).splitlines()[0]}. "
                           "Download it on a machine with network (huggingface-cli download ...) and pass the folder, "
                           "or build the offline tiny model with `rxr init-tiny`") from None
    if adapter:
        from peft import PeftModel

        if not (Path(adapter) / "adapter_config.json").is_file():
            raise BackendError(f"--adapter {adapter} holds no adapter_config.json; pass a folder written by `rxr sft` or `rxr grpo-*`")
        model = PeftModel.from_pretrained(model, adapter, is_trainable=for_training)
    if tok.pad_token_id is None:
        tok.pad_token = tok.eos_token
    tok.padding_side = "left"
    if not load_in_4bit:  # a quantized model is placed by bitsandbytes
        model.to(dev)
    if not for_training:
        model.eval()
    return model, tok, dev


def greedy_ids(model, tok, prompt_ids: list[int], n: int) -> list[int]:
    """``n`` greedy token ids after ``prompt_ids`` (no early stop), for conversion checks."""
    import torch

    x = torch.tensor([prompt_ids], device=model.device)
    with torch.no_grad():
        seq = model.generate(x, attention_mask=torch.ones_like(x), max_new_tokens=n, min_new_tokens=n,
                             do_sample=False, temperature=None, top_p=None, top_k=None, pad_token_id=tok.pad_token_id)
    return seq[0, len(prompt_ids):].tolist()


class HFBackend:
    """A Hugging Face causal LM (+ LoRA adapter), prompted through its chat template in left-padded batches."""

    def __init__(self, model_id: str, adapter: str | None = None, device: str | None = None, dtype: str | None = None,
                 batch_size: int = 8):
        self.model, self.tok, self.device = load_hf(model_id, adapter, device, dtype)
        self.name = hub_id(model_id) + (f"+{adapter}" if adapter else "")
        self.batch_size = batch_size

    @classmethod
    def wrap(cls, model, tok, name: str, batch_size: int = 8) -> HFBackend:
        """A backend over a model already in memory (a trainer's, evaluated between steps)."""
        self = cls.__new__(cls)
        self.model, self.tok, self.device, self.name, self.batch_size = model, tok, model.device, name, batch_size
        return self

    def render(self, messages: Messages) -> str:
        """The conversation as prompt text through the tokenizer's chat template; BackendError if it has none."""
        if not self.tok.chat_template:
            raise BackendError(f"{self.name} has no chat template; use an Instruct model or add chat_template to its tokenizer")
        return self.tok.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)

    def _eos_ids(self) -> list[int]:
        eos = self.model.generation_config.eos_token_id
        ids = list(eos) if isinstance(eos, (list, tuple)) else ([eos] if eos is not None else [])
        if self.tok.eos_token_id is not None and self.tok.eos_token_id not in ids:
            ids.append(self.tok.eos_token_id)
        return ids

    def generate(self, batch: Sequence[Messages], cfg: GenConfig) -> list[Generation]:
        """One Generation per conversation, ``batch_size`` at a time; each reports its batch's mean wall time."""
        out: list[Generation] = []
        for i in range(0, len(batch), self.batch_size):
            out += self._generate_texts([self.render(m) for m in batch[i:i + self.batch_size]], cfg)
        return out

    def _generate_texts(self, texts: list[str], cfg: GenConfig, min_new_tokens: int | None = None) -> list[Generation]:
        import torch

        enc = self.tok(texts, return_tensors="pt", padding=True, add_special_tokens=False).to(self.device)
        kw = dict(max_new_tokens=cfg.max_new_tokens, pad_token_id=self.tok.pad_token_id, eos_token_id=self._eos_ids())
        if min_new_tokens:
            kw["min_new_tokens"] = min_new_tokens
        if cfg.temperature > 0:
            torch.manual_seed(cfg.seed)
            kw.update(do_sample=True, temperature=cfg.temperature, top_p=cfg.top_p)
        else:
            kw.update(do_sample=False, temperature=None, top_p=None, top_k=None)
        stream = None
        if cfg.on_text is not None and len(texts) == 1:
            stream = _stream_criteria(self.tok, enc["input_ids"].shape[1], set(self._eos_ids()) | {self.tok.pad_token_id},
                                      cfg.on_text)
            kw["stopping_criteria"] = [stream]
        t = time.perf_counter()
        with torch.no_grad():
            seq = self.model.generate(**enc, **kw)
        dt = time.perf_counter() - t
        new = seq[:, enc["input_ids"].shape[1]:]
        eos = set(self._eos_ids()) | {self.tok.pad_token_id}
        res = []
        for row, mask in zip(new.tolist(), enc["attention_mask"].tolist()):
            n = len(row)
            for j, tid in enumerate(row):
                if tid in eos:
                    n = j
                    break
            finish = "stop" if n < len(row) else "length"
            text = self.tok.decode(row[:n], skip_special_tokens=True)
            if stream is not None:
                finish = "cancelled" if stream.stream.stopped else finish
                stream.stream.push(text, final=True)
            res.append(Generation(text, int(sum(mask)), n, dt / len(texts), finish))
        return res

    def bench_generate(self, messages: Messages, n: int) -> Generation:
        """Exactly ``n`` greedy tokens (EOS suppressed), for benchmarks."""
        return self._generate_texts([self.render(messages)], GenConfig(max_new_tokens=n), min_new_tokens=n)[0]

    def greedy_ids(self, prompt_ids: list[int], n: int) -> list[int]:
        """``n`` greedy token ids after ``prompt_ids`` from this model (no early stop), for conversion checks."""
        return greedy_ids(self.model, self.tok, prompt_ids, n)

    def close(self) -> None:
        self.model = None


def _stream_criteria(tok, prompt_len: int, eos: set, on_text):
    """A stopping criterion that streams the text decoded so far, and stops when the receiver asks to."""
    import torch
    from transformers import StoppingCriteria

    class StreamCriteria(StoppingCriteria):
        def __init__(self):
            self.stream = TextStream(on_text)

        def __call__(self, input_ids, scores, **kw):
            row = input_ids[0, prompt_len:].tolist()
            row = row[:next((j for j, x in enumerate(row) if x in eos), len(row))]
            self.stream.push(tok.decode(row, skip_special_tokens=True))
            return torch.full((input_ids.shape[0],), self.stream.stopped, dtype=torch.bool, device=input_ids.device)

    return StreamCriteria()
