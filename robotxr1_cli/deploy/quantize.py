"""`rxr quantize`: Hugging Face Qwen2 or llama model (+ LoRA) -> GGUF -> llama.cpp quantization, self-checked.

Conversion writes the qwen2 or the llama architecture (SmolLM2; Q and K rows permuted for llama.cpp's rope)
with the ``gguf`` package: the
hyperparameters llama.cpp reads, every tensor under its GGUF name (biases,
tied or untied output), and the tokenizer (byte-level BPE 'gpt2' model with
the 'qwen2' or 'smollm' pre-tokenizer, merges, token types with the special tokens as
CONTROL, eos/pad/bos ids, chat template). K-quants and Q8_0 are then made by
llama.cpp's own quantizer. Afterwards the GGUF is loaded with llama.cpp and
its tokenization and greedy tokens are compared with the HF model's.
"""

from __future__ import annotations

import ctypes
import os
import random
import time
from pathlib import Path

from robotxr1_cli.errors import BackendError, BadConfig

TYPES = {"f32": 0, "f16": 1, "q8_0": 7, "q4_k_m": 15, "q5_k_m": 17, "q6_k": 18}
SAMPLE_PROMPT = [{"role": "system", "content": "You tune the MPC of a race car."},
                 {"role": "user", "content": "Human instruction: Drive at 2.5 m/s and stay on the centerline."}]


def load_merged(model_dir: str, adapter: str | None):
    """The HF model in float32 on the CPU, with the LoRA adapter merged in."""
    from robotxr1_cli.llm.backends.hf import load_hf

    model, tok, _ = load_hf(model_dir, adapter=adapter, device="cpu", dtype="fp32")
    if adapter:
        model = model.merge_and_unload()
    if getattr(model.config, "model_type", "") not in ARCHS:
        raise BadConfig(f"rxr quantize converts the qwen2 (Qwen2/Qwen2.5) and llama (SmolLM2) architectures; "
                        f"{model_dir} is '{getattr(model.config, 'model_type', '?')}'")
    return model, tok


# model_type -> (llama.cpp pre-tokenizer, whether Q and K are stored permuted for llama.cpp's rope)
ARCHS = {"qwen2": ("qwen2", False), "llama": ("smollm", True)}


def permute_rope(w, n_head: int):
    """A llama Q or K projection in the row order llama.cpp's rope expects (pairs interleaved per head), as
    llama.cpp's own converter writes it; ``n_head`` is the KV head count for K."""
    return w.reshape(n_head, 2, w.shape[0] // n_head // 2, *w.shape[1:]).swapaxes(1, 2).reshape(w.shape)


def _token_table(tok, n_vocab: int):
    import gguf

    vocab = tok.get_vocab()
    by_id = {i: t for t, i in vocab.items()}
    added = getattr(tok, "added_tokens_decoder", {}) or {}
    tokens, types = [], []
    for i in range(n_vocab):
        if i not in by_id:
            tokens.append(f"[PAD{i}]")
            types.append(gguf.TokenType.UNUSED)
        elif i in added:
            tokens.append(added[i].content)
            types.append(gguf.TokenType.CONTROL if added[i].special else gguf.TokenType.USER_DEFINED)
        else:
            tokens.append(by_id[i])
            types.append(gguf.TokenType.NORMAL)
    return tokens, types


def write_gguf(model, tok, model_dir: str, out: Path, outtype: str = "f16", name: str = "rxr-model") -> dict:
    """Write the model and its tokenizer to ``out`` as a qwen2 GGUF; returns the tensor and vocabulary counts.

    ``outtype`` ``f16`` stores matrices in float16 (1-D tensors stay float32); anything else writes all float32.
    """
    import gguf
    import numpy as np

    cfg = model.config
    n_layers = cfg.num_hidden_layers
    arch = cfg.model_type
    pre, permuted = ARCHS[arch]
    w = gguf.GGUFWriter(str(out), arch)
    w.add_name(name)
    w.add_context_length(cfg.max_position_embeddings)
    w.add_embedding_length(cfg.hidden_size)
    w.add_block_count(n_layers)
    w.add_feed_forward_length(cfg.intermediate_size)
    w.add_head_count(cfg.num_attention_heads)
    w.add_head_count_kv(cfg.num_key_value_heads)
    w.add_layer_norm_rms_eps(cfg.rms_norm_eps)
    rope = getattr(cfg, "rope_theta", None) or (getattr(cfg, "rope_parameters", None) or {}).get("rope_theta", 10000.0)
    w.add_rope_freq_base(float(rope))
    if arch == "llama":
        w.add_rope_dimension_count(getattr(cfg, "head_dim", None) or cfg.hidden_size // cfg.num_attention_heads)
        w.add_vocab_size(cfg.vocab_size)
    w.add_file_type(gguf.LlamaFileType.MOSTLY_F16 if outtype == "f16" else gguf.LlamaFileType.ALL_F32)
    # tokenizer
    n_vocab = cfg.vocab_size
    tokens, types = _token_table(tok, n_vocab)
    w.add_tokenizer_model("gpt2")
    w.add_tokenizer_pre(pre)
    w.add_token_list(tokens)
    w.add_token_types(types)
    sv = gguf.SpecialVocab(model_dir, load_merges=True, n_vocab=n_vocab)
    if not sv.merges:
        raise BadConfig(f"{model_dir}: no BPE merges in tokenizer.json; rxr quantize needs a byte-level BPE tokenizer")
    w.add_token_merges(sv.merges)
    eos = tok.eos_token_id
    pad = tok.pad_token_id if tok.pad_token_id is not None else eos
    bos = cfg.bos_token_id if cfg.bos_token_id is not None else pad  # llama.cpp guesses 11 when unset
    w.add_eos_token_id(eos)
    w.add_pad_token_id(pad)
    w.add_bos_token_id(bos)
    w.add_add_bos_token(False)
    if tok.chat_template:
        w.add_chat_template(tok.chat_template)
    # tensors
    tmap = gguf.get_tensor_name_map(gguf.MODEL_ARCH.LLAMA if arch == "llama" else gguf.MODEL_ARCH.QWEN2, n_layers)
    sd = model.state_dict()
    tied = bool(getattr(cfg, "tie_word_embeddings", False))
    n_tensors = 0
    for hf_name, t in sd.items():
        if hf_name.endswith("rotary_emb.inv_freq"):
            continue
        if hf_name == "lm_head.weight" and tied:
            continue
        gname = tmap.get_name(hf_name, try_suffixes=(".weight", ".bias"))
        if gname is None:
            raise BadConfig(f"no GGUF name for tensor '{hf_name}'; is this a plain {arch} checkpoint?")
        a = t.detach().to("cpu").float().numpy()
        if permuted and hf_name.endswith("q_proj.weight"):
            a = permute_rope(a, cfg.num_attention_heads)
        elif permuted and hf_name.endswith("k_proj.weight"):
            a = permute_rope(a, cfg.num_key_value_heads)
        if outtype == "f16" and a.ndim == 2:
            a = a.astype(np.float16)
        w.add_tensor(gname, np.ascontiguousarray(a))
        n_tensors += 1
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    return {"tensors": n_tensors, "vocab": n_vocab, "tied_embeddings": tied}


def llama_quantize(src: Path, dst: Path, qtype: str, threads: int | None = None) -> None:
    """Quantize the GGUF ``src`` into ``dst`` as ``qtype`` (a key of TYPES) with llama.cpp; BackendError on failure."""
    import llama_cpp

    params = llama_cpp.llama_model_quantize_default_params()
    params.ftype = TYPES[qtype]
    params.nthread = threads or os.cpu_count() or 1
    from llama_cpp._utils import suppress_stdout_stderr

    with suppress_stdout_stderr(disable=bool(os.environ.get("RXR_DEBUG"))):  # llama.cpp logs every tensor
        rc = llama_cpp.llama_model_quantize(str(src).encode(), str(dst).encode(), ctypes.byref(params))
    if rc != 0:
        raise BackendError(f"llama.cpp failed to quantize {src} to {qtype} (code {rc})")


def sample_strings(n: int, seed: int = 0) -> list[str]:
    """Strings for the tokenizer check: real prompts, answers, numbers, unicode and noise."""
    from robotxr1_cli.llm.tiny import corpus

    rng = random.Random(seed)
    base = corpus(seed, n_decision=40)
    alphabet = "abcdefghijklmnopqrstuvwxyz ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789.,:;'\"{}[]()<>_-+=*/\\!?\n\t äöüéßλ→°€漢字🚗"
    out = []
    specials = ["<|im_start|>", "<|im_end|>", "<|endoftext|>"]
    for i in range(n):
        if i % 10 == 9:  # chat markup inside text: both sides must read special tokens as one token
            out.append(f"{rng.choice(specials)}user\n{rng.choice(base)[:40]}{rng.choice(specials)}")
            continue
        r = i % 3
        if r == 0:
            s = rng.choice(base)
            a = rng.randrange(len(s))
            out.append(s[a:a + rng.randint(1, 200)])
        elif r == 1:
            out.append("".join(rng.choice(alphabet) for _ in range(rng.randint(1, 60))))
        else:
            out.append(f"{rng.uniform(-20, 100):.{rng.randint(0, 4)}f} m/s {rng.choice(['qv', 'qn', 'v_max'])}={rng.randint(0, 10 ** 6)}")
    return out


def verify(model, tok, gguf_path: Path, n_tokens: int = 32, n_strings: int = 300) -> dict:
    """Tokenizer agreement and greedy-token agreement between the HF model and the GGUF."""
    from robotxr1_cli.llm.backends.gguf import greedy_ids as gguf_greedy
    from robotxr1_cli.llm.backends.gguf import open_llama
    from robotxr1_cli.llm.backends.hf import greedy_ids as hf_greedy

    llm = open_llama(gguf_path, n_ctx=1024)
    try:
        strings = sample_strings(n_strings)
        tok_mismatch = sum(tok.encode(s, add_special_tokens=False) != llm.tokenize(s.encode(), add_bos=False, special=True)
                           for s in strings)
        text = tok.apply_chat_template(SAMPLE_PROMPT, add_generation_prompt=True, tokenize=False)
        ids = tok.encode(text, add_special_tokens=False)
        hf_ids = hf_greedy(model, tok, ids, n_tokens)
        gg_ids = gguf_greedy(llm, ids, n_tokens)
    finally:
        llm.close()
    first = next((i for i, (a, b) in enumerate(zip(hf_ids, gg_ids)) if a != b), None)
    return {"tokenizer_strings": len(strings), "tokenizer_mismatches": tok_mismatch, "greedy_tokens": n_tokens,
            "greedy_equal": sum(a == b for a, b in zip(hf_ids, gg_ids)), "first_divergence": first}


def run_quantize(model_dir: str, out: str | Path, qtype: str = "q5_k_m", adapter: str | None = None,
                 check: bool = True, force: bool = False) -> dict:
    """Convert a HF model (+ LoRA) to a GGUF of ``qtype`` at ``out``, atomically; returns a summary of the run.

    With ``check`` the summary includes the tokenizer and greedy-token comparison with the HF model (``verify``).
    """
    from robotxr1_cli.files import atomic_path

    qtype = qtype.lower()
    if qtype not in TYPES:
        raise BadConfig(f"unknown --type '{qtype}'; use one of {', '.join(TYPES)}")
    out = Path(out)
    if out.suffix != ".gguf":
        raise BadConfig(f"--out {out} must end in .gguf")
    if out.exists() and not force:
        raise BadConfig(f"{out} exists; pass --force to overwrite")
    t0 = time.perf_counter()
    from robotxr1_cli.llm.pretrained import resolve

    model_dir = resolve(model_dir)  # a packaged model's alias: its converted folder (its tokenizer.json is read)
    model, tok = load_merged(model_dir, adapter)
    info = {"model": model_dir, "adapter": adapter, "type": qtype, "out": str(out),
            "parameters": sum(p.numel() for p in model.parameters())}
    with atomic_path(out, suffix=".gguf") as final:
        if qtype in ("f16", "f32"):
            info |= write_gguf(model, tok, model_dir, final, qtype)
        else:
            tmp = final.with_name(final.name + ".f16")
            try:
                info |= write_gguf(model, tok, model_dir, tmp, "f16")
                llama_quantize(tmp, final, qtype)
            finally:
                tmp.unlink(missing_ok=True)
        if check:
            info["check"] = verify(model, tok, final)
    info["bytes"] = out.stat().st_size
    info["seconds"] = round(time.perf_counter() - t0, 2)
    return info
