"""A tiny Qwen2-architecture model built by the project itself (`rxr init-tiny`).

Model weights cannot be downloaded everywhere, so every code path (HF
backend, LoRA, TRL training, GGUF conversion, llama.cpp, the HTTP server)
runs on this model: a few million parameters, widths that are multiples of
256 (K-quants need rows of 256), and a byte-level BPE tokenizer trained on
the project's own prompt corpus with the Qwen2 pre-tokenizer (digits one per
token), Qwen's ChatML special tokens and chat template. It starts untrained.
"""

from __future__ import annotations

import json
import random
from dataclasses import asdict, dataclass
from pathlib import Path

from robotxr1_cli.errors import BadConfig

# The Qwen2 pre-tokenizer split (llama.cpp's pre-tokenizer 'qwen2' uses the same).
QWEN2_SPLIT = (
    r"(?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+"
)
ENDOFTEXT, IM_START, IM_END = "<|endoftext|>", "<|im_start|>", "<|im_end|>"
SPECIAL_TOKENS = [ENDOFTEXT, IM_START, IM_END]
CHAT_TEMPLATE = (
    "{%- for message in messages %}"
    "{{- '<|im_start|>' + message['role'] + '\\n' + message['content'] + '<|im_end|>' + '\\n' }}"
    "{%- endfor %}"
    "{%- if add_generation_prompt %}{{- '<|im_start|>assistant\\n' }}{%- endif %}"
)


@dataclass
class TinySpec:
    """The tiny model's shape: widths, layers, attention and KV heads, context, vocab cap, seed, tied embeddings."""

    hidden_size: int = 256
    intermediate_size: int = 768
    num_hidden_layers: int = 4
    num_attention_heads: int = 4
    num_key_value_heads: int = 2
    max_position_embeddings: int = 4096
    vocab_size: int = 4096  # upper bound for the BPE trainer; the real size is what it learns
    seed: int = 0
    tie_embeddings: bool = True  # Qwen2.5 0.5B-3B tie them, 7B does not

    def check(self):
        """Raise BadConfig unless the widths are multiples of 256, the head counts divide evenly and there is a layer."""
        for k in ("hidden_size", "intermediate_size"):
            v = getattr(self, k)
            if v <= 0 or v % 256:
                raise BadConfig(f"--{k.replace('_', '-')} must be a positive multiple of 256 (K-quants work on rows of 256), got {v}")
        if self.hidden_size % self.num_attention_heads or self.num_attention_heads % self.num_key_value_heads:
            raise BadConfig("heads must divide the hidden size and KV heads must divide the heads")
        if self.num_hidden_layers < 1:
            raise BadConfig("--layers must be at least 1")


def corpus(seed: int = 0, n_decision: int = 200) -> list[str]:
    """Texts the tokenizer learns from: the real prompts and answers of both roles."""
    from robotxr1_cli.env.behaviours import load_set
    from robotxr1_cli.llm.prompts import decision_messages, mpc_messages
    from robotxr1_cli.llm.rag import ROLE_FILES, read_memories
    from robotxr1_cli.params import SCHEMA
    from robotxr1_cli.paths import RAG_DIR

    rng = random.Random(seed)
    mems = read_memories(RAG_DIR / ROLE_FILES["mpc"])
    hints = read_memories(RAG_DIR / ROLE_FILES["decision"])
    texts: list[str] = []
    instructions = [p.prompt for s in ("B", "B'") for p in load_set(s)]
    instructions += ["Don't move", "Reverse the car", "Drive forward", "Oscillate!", "Drive close to the left wall",
                     "Drive on the centerline", "Drive faster than 3 m/s", "Drive on the racing line"]
    for ins in instructions:
        msgs = mpc_messages(ins, rng.sample(mems, 5))
        texts += [m["content"] for m in msgs]
    for _ in range(n_decision):
        n = rng.randint(3, 12)
        win = {"rate_hz": 10, "reversing": rng.random() < 0.2, "crashed": rng.random() < 0.1,
               "samples": [{"s": rng.uniform(0, 80), "d": rng.uniform(-1, 1), "s_speed": rng.uniform(-2, 6),
                            "d_speed": rng.uniform(-1, 1), "d_left": rng.uniform(0, 2), "d_right": rng.uniform(0, 2)}
                           for _ in range(n)]}
        texts.append(decision_messages(rng.choice(instructions), win, rng.sample(hints, 5))[1]["content"])
    for _ in range(300):  # answers of the right shape, with numbers in every range
        chosen = rng.sample(list(SCHEMA), rng.randint(1, 5))
        body = ", ".join(f"'{p.name}': {round(rng.uniform(p.low, p.high), rng.choice([0, 1, 2]))}" for p in chosen)
        texts.append(f"<reasoning>The goal is {rng.choice(instructions).lower()}.</reasoning>\n"
                     f"<answer>new_mpc_params = {{{body}}}</answer>")
        texts.append(f"<reasoning>The mean s_speed is {rng.uniform(-2, 6):.2f} m/s.</reasoning>\n<explanation>"
                     f"The car {'does' if rng.random() < .5 else 'does not'} follow the instruction.</explanation>\n"
                     f"<answer>Adhering to Human: {rng.choice(['True', 'False'])}</answer>")
    return texts


def train_tokenizer(texts: list[str], vocab_size: int):
    """A byte-level BPE tokenizer trained on ``texts`` with Qwen2's pre-tokenizer split and ChatML special tokens."""
    from tokenizers import Regex, Tokenizer, decoders, models, normalizers, pre_tokenizers, processors, trainers

    tok = Tokenizer(models.BPE())
    tok.normalizer = normalizers.NFC()
    tok.pre_tokenizer = pre_tokenizers.Sequence([
        pre_tokenizers.Split(Regex(QWEN2_SPLIT), behavior="isolated", invert=False),
        pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
    ])
    tok.post_processor = processors.ByteLevel(trim_offsets=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, min_frequency=2, special_tokens=SPECIAL_TOKENS,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False)
    tok.train_from_iterator(texts, trainer)
    return tok


def build_tiny(out: str | Path, spec: TinySpec | None = None, force: bool = False) -> dict:
    """Write an untrained tiny model + tokenizer as a Hugging Face model directory."""
    import torch
    from transformers import PreTrainedTokenizerFast, Qwen2Config, Qwen2ForCausalLM
    from transformers.utils import logging as hf_logging

    hf_logging.disable_progress_bar()

    from robotxr1_cli.files import atomic_dir

    spec = spec or TinySpec()
    spec.check()
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not force:
        raise BadConfig(f"{out} exists and is not empty; pass --force to overwrite or pick another --out")
    texts = corpus(spec.seed)
    tok = train_tokenizer(texts, spec.vocab_size)
    hf_tok = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token=IM_END, pad_token=ENDOFTEXT, unk_token=None,
                                     model_max_length=spec.max_position_embeddings, clean_up_tokenization_spaces=False)
    hf_tok.chat_template = CHAT_TEMPLATE
    ids = {t: tok.token_to_id(t) for t in SPECIAL_TOKENS}
    torch.manual_seed(spec.seed)
    cfg = Qwen2Config(
        vocab_size=tok.get_vocab_size(), hidden_size=spec.hidden_size, intermediate_size=spec.intermediate_size,
        num_hidden_layers=spec.num_hidden_layers, num_attention_heads=spec.num_attention_heads,
        num_key_value_heads=spec.num_key_value_heads, max_position_embeddings=spec.max_position_embeddings,
        rope_parameters={"rope_type": "default", "rope_theta": 1_000_000.0}, rms_norm_eps=1e-6, tie_word_embeddings=spec.tie_embeddings, hidden_act="silu",
        bos_token_id=ids[ENDOFTEXT], eos_token_id=ids[IM_END], pad_token_id=ids[ENDOFTEXT],
    )
    model = Qwen2ForCausalLM(cfg)
    model.generation_config.eos_token_id = [ids[IM_END], ids[ENDOFTEXT]]
    model.generation_config.pad_token_id = ids[ENDOFTEXT]
    with atomic_dir(out) as tmp:
        model.save_pretrained(tmp)
        hf_tok.save_pretrained(tmp)
        cfg_path = Path(tmp) / "tokenizer_config.json"
        tc = json.loads(cfg_path.read_text())
        tc["tokenizer_class"] = "Qwen2Tokenizer"  # Qwen2 split + NFC, what llama.cpp's 'qwen2' pre-tokenizer does
        tc["add_bos_token"] = False
        cfg_path.write_text(json.dumps(tc, indent=2))
        (Path(tmp) / "rxr_tiny.json").write_text(json.dumps(asdict(spec) | {"corpus_texts": len(texts)}, indent=2))
    n_params = sum(p.numel() for p in model.parameters())
    return {"out": str(out), "parameters": n_params, "vocab_size": cfg.vocab_size, "corpus_texts": len(texts),
            "hidden_size": spec.hidden_size, "layers": spec.num_hidden_layers}
