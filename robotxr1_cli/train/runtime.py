"""What the three trainers share: the model, the hardware checks, the logs, resuming and saving.

One code path for every size: the tiny model on a CPU (fp32) and Qwen2.5 on
a GPU (bf16, optionally 4-bit through bitsandbytes, optionally vLLM in TRL's
colocate mode). Paths that need what the machine lacks fail at once with a
message that says what to install or which flag to drop.

The run folder holds ``metrics.jsonl`` (one row per optimizer step),
``completions.jsonl`` (GRPO: every completion with what became of it),
``evals.jsonl``, TensorBoard logs in ``tb/``, checkpoints in
``checkpoints/`` and, at the end, the adapter (or the model) with its
tokenizer; ``merged/`` with ``--merge``.
"""

from __future__ import annotations

import ctypes
import importlib.util
import json
import logging
import os
import platform
import shutil
import sys
import time
from pathlib import Path

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.files import atomic_path, write_json
from robotxr1_cli.llm.backends.hf import HFBackend, load_hf
from robotxr1_cli.train.config import config_dict

# nothing here may call home: TRL and the hub send telemetry unless told not to
os.environ.setdefault("HF_HUB_DISABLE_TELEMETRY", "1")
os.environ.setdefault("TRL_EXPERIMENTAL_SILENCE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")


def check_hardware(cfg) -> str:
    """The training device, after the checks that ``--load-in-4bit`` and ``--vllm`` need."""
    import torch

    cuda = torch.cuda.is_available()
    device = cfg.device or ("cuda" if cuda else "cpu")
    if device == "cuda" and not cuda:
        raise BadConfig("--device cuda: no CUDA device is visible (torch.cuda.is_available() is False); drop --device")
    if getattr(cfg, "load_in_4bit", False):
        if not cuda:
            raise BadConfig("--load-in-4bit needs a CUDA GPU (bitsandbytes 4-bit kernels); on a CPU train without it")
        if importlib.util.find_spec("bitsandbytes") is None:
            raise BadConfig("--load-in-4bit needs bitsandbytes: pip install bitsandbytes")
    if getattr(cfg, "vllm", None):
        if not cuda:
            raise BadConfig(f"--vllm {cfg.vllm} needs a CUDA GPU; on a CPU generation runs in transformers (drop --vllm)")
        if importlib.util.find_spec("vllm") is None:
            raise BadConfig(f"--vllm {cfg.vllm} needs vLLM: pip install 'robotxr1-cli[vllm]' (the version rxr's TRL "
                            "supports), or drop --vllm")
    return device


def load_model(cfg, device: str):
    """(model, tokenizer, peft_config): a LoRA config to apply, or None (full training, or a given adapter)."""
    import torch
    from peft import LoraConfig

    dtype = "bf16" if device == "cuda" and torch.cuda.is_bf16_supported() else ("fp16" if device == "cuda" else "fp32")
    model, tok, _ = load_hf(cfg.model, adapter=cfg.adapter, device=device, dtype=dtype, for_training=True,
                            load_in_4bit=cfg.load_in_4bit)
    model.config.use_cache = False
    peft_config = None
    if not cfg.full and not cfg.adapter:
        peft_config = LoraConfig(r=cfg.lora_r, lora_alpha=cfg.lora_alpha, lora_dropout=cfg.lora_dropout,
                                 target_modules=list(cfg.lora_targets), task_type="CAUSAL_LM")
    return model, tok, peft_config


def common_args(cfg, device: str) -> dict:
    """TrainingArguments fields every trainer sets the same way."""
    import torch

    out = Path(cfg.out)
    auto = device == "cuda" and torch.cuda.is_bf16_supported()
    bf16 = auto if getattr(cfg, "bf16", None) is None else bool(cfg.bf16)
    if bf16 and device == "cuda" and not torch.cuda.is_bf16_supported():
        raise BadConfig("--bf16: this GPU has no bf16 support; drop --bf16 (fp16 is used)")
    os.environ["TENSORBOARD_LOGGING_DIR"] = str(out / "tb")  # transformers 5 reads it when the trainer is built
    return dict(
        output_dir=str(out / "checkpoints"), max_steps=cfg.max_steps, learning_rate=cfg.learning_rate,
        weight_decay=cfg.weight_decay, lr_scheduler_type=cfg.lr_scheduler,
        # transformers 5 takes a ratio as a float below 1 in warmup_steps
        warmup_steps=cfg.warmup_ratio if cfg.warmup_ratio > 0 else cfg.warmup_steps,
        max_grad_norm=cfg.max_grad_norm, logging_steps=cfg.logging_steps,
        save_steps=cfg.save_steps, save_strategy="steps", seed=cfg.seed, data_seed=cfg.seed,
        bf16=bf16, fp16=device == "cuda" and not bf16 and getattr(cfg, "bf16", None) is None, use_cpu=device == "cpu",
        # transformers 5.23 renamed gradient_checkpointing (TRL's default: on) to activation_checkpointing
        activation_checkpointing=device == "cuda" if getattr(cfg, "gradient_checkpointing", None) is None
        else bool(cfg.gradient_checkpointing),
        report_to=list(cfg.report_to), disable_tqdm=True,
        dataloader_num_workers=0, save_total_limit=cfg.keep_checkpoints or None,
    )


def checkpoint_folders(folder: Path) -> tuple[list[Path], list[Path]]:
    """(complete, incomplete) ``checkpoint-N`` folders of ``folder``, each by step. The trainer writes
    ``trainer_state.json`` last, so a folder without a readable one is a save that was cut off (a kill -9, a full
    disk): resuming from it fails inside the trainer."""
    complete, incomplete = [], []
    folders = [d for d in folder.glob("checkpoint-*") if d.is_dir() and d.name[len("checkpoint-"):].isdigit()]
    for d in sorted(folders, key=lambda d: step_of(str(d))):
        try:
            json.loads((d / "trainer_state.json").read_text())
            complete.append(d)
        except (OSError, ValueError):
            incomplete.append(d)
    return complete, incomplete


def checkpoint_to_resume(cfg) -> str | None:
    """The last complete checkpoint with ``--resume``; refuse to train over an earlier run's checkpoints without it.
    Cut-off saves after that checkpoint are removed on resume (the resumed run saves those steps again)."""
    ck = Path(cfg.out) / "checkpoints"
    complete, incomplete = checkpoint_folders(ck) if ck.is_dir() else ([], [])
    last = str(complete[-1]) if complete else None
    if cfg.resume:
        if last is None:
            cut = f" ({', '.join(d.name for d in incomplete)} cut off while saving)" if incomplete else ""
            raise BadConfig(f"--resume: no complete checkpoint in {ck}{cut}; start without --resume in another --out")
        if step_of(last) >= cfg.max_steps:  # the trainer would run one step past max_steps
            raise BadConfig(f"--resume: {Path(last).name} already reached --max-steps {cfg.max_steps}, so the run is "
                            "finished; pass a larger --max-steps to train further")
        if process_rank()[0] == 0:
            for d in incomplete:
                if step_of(str(d)) > step_of(last):
                    shutil.rmtree(d, ignore_errors=True)
                    logging.getLogger(__name__).warning("removed %s: its save was cut off; the run saves that step "
                                                        "again", d)
        return last
    if complete or incomplete:
        name = (complete or incomplete)[-1].name
        raise BadConfig(f"{cfg.out} holds checkpoints of an earlier run ({name}); pass --resume to "
                        "continue it, or choose another --out")
    return None


def process_rank() -> tuple[int, int]:
    """(rank, world size) of this trainer process: (0, 1) unless a launcher (accelerate, torchrun) started several."""
    try:
        return int(os.environ.get("RANK", "0")), max(1, int(os.environ.get("WORLD_SIZE", "1")))
    except ValueError:
        return 0, 1


def log_name(name: str, rank: int | None = None) -> str:
    """A log's file name for a rank: ``metrics.jsonl`` on rank 0, ``metrics.rank1.jsonl`` on rank 1, ..."""
    rank = process_rank()[0] if rank is None else rank
    if rank == 0:
        return name
    stem, dot, ext = name.partition(".")
    return f"{stem}.rank{rank}{dot}{ext}"


# mallopt(3) parameters (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4


def keep_freed_memory() -> bool:
    """Tell glibc's malloc to serve the main thread's blocks from its heap and keep what is freed; True when it
    took effect.

    By default glibc maps each block above 32 MiB afresh and unmaps it on free, so every CPU training step
    page-faulted its logits (tokens x 49,152 floats for SmolLM2) and their gradients in again: on a 2-core EPYC that
    was about half of an SFT step's time (docs/training.md). Kept memory is reused by the next step instead. The
    setting is process-wide and stays: the process keeps its peak heap until it exits, and with it a judge SFT of
    SmolLM2 held 21.8 GB resident after 101 steps, 9.8 GB a minute after a restart (glibc's default: not measured), so
    the trainers call it only when ``RXR_MALLOC=keep`` asks (``start_run``). Blocks above 64 MiB
    that another thread asks for are still mapped and unmapped (glibc's per-thread heaps cannot hold them); torch's
    autograd and the trainer loop run on the main thread. Other C libraries and platforms are left alone (False)."""
    if not sys.platform.startswith("linux"):
        return False
    if platform.libc_ver()[0] != "glibc" or "LD_PRELOAD" in os.environ:  # musl, or jemalloc/tcmalloc preloaded
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    # a trim threshold of -1 becomes SIZE_MAX (never trim): the largest int, 2 GiB, let a step's freed top go back
    # to the kernel and page-fault in again (steps 1.7x slower)
    no_mmap = mallopt(_M_MMAP_MAX, 0)
    return bool(mallopt(_M_TRIM_THRESHOLD, -1)) and bool(no_mmap)


def start_run(cfg, logs: tuple[str, ...] = ("metrics.jsonl",)) -> tuple[str, str | None, Path]:
    """(device, checkpoint to resume, run folder): the hardware checks, the resume rule, and the logs cut back
    to the resumed step (a resumed run logs the later steps again). Each rank has its own logs (``log_name``)."""
    device = check_hardware(cfg)
    if device == "cpu" and os.environ.get("RXR_MALLOC", "") == "keep" and keep_freed_memory():
        logging.getLogger(__name__).info("RXR_MALLOC=keep: malloc keeps freed memory")
    resume = checkpoint_to_resume(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in logs:
        truncate_log(out / log_name(name), step_of(resume))
    return device, resume, out


def step_of(checkpoint: str | None) -> int:
    """The step number of a checkpoint folder (``checkpoint-N`` -> N); 0 when there is none."""
    return int(Path(checkpoint).name.rsplit("-", 1)[-1]) if checkpoint else 0


def truncate_log(path: Path, step: int) -> None:
    """Keep the rows of a JSONL log up to ``step`` (a resumed run logs the later steps again)."""
    if not path.is_file():
        return
    rows = [x for x in path.read_text().splitlines() if x.strip() and json.loads(x).get("step", 0) <= step]
    with atomic_path(path) as tmp:
        tmp.write_text("".join(r + "\n" for r in rows))


def append_jsonl(path: Path, rows: list[dict]) -> None:
    """Append ``rows`` to a JSONL log and fsync it (in place, not atomic: a log grows as the run goes)."""
    with open(path, "a") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
        f.flush()
        os.fsync(f.fileno())


def in_memory_backend(model, tok, name: str) -> HFBackend:
    """The model being trained, as a text backend (the evaluation callbacks ask it like any model)."""
    return HFBackend.wrap(model, tok, name)


class StepLog:
    """The TrainerCallback that writes metrics.jsonl and drives the progress line."""

    KEEP = ("loss", "reward", "reward_std", "kl", "learning_rate", "grad_norm", "entropy", "frac_reward_zero_std",
            "completions/mean_length", "completions/clipped_ratio", "mean_token_accuracy", "num_tokens")

    def __init__(self, out: Path, max_steps: int, timing: dict | None = None, progress=None):
        from transformers import TrainerCallback

        self.path = out / log_name("metrics.jsonl")
        self.max_steps = max_steps
        self.timing = timing if timing is not None else {}
        self.progress = progress
        self._t_step: float | None = None
        self._step_s: float | None = None
        self._t0 = time.perf_counter()
        self._first_step: int | None = None
        log = self

        class _CB(TrainerCallback):
            def on_step_begin(self, args, state, control, **kw):
                log._t_step, log._step_s = time.perf_counter(), None

            def on_step_end(self, args, state, control, **kw):  # before any evaluation of this step
                if log._t_step is not None:
                    log._step_s = time.perf_counter() - log._t_step

            def on_log(self, args, state, control, logs=None, **kw):
                log.write(state.global_step, logs or {})

        self.callback = _CB()

    def write(self, step: int, logs: dict) -> None:
        """Append one step's row to metrics.jsonl (kept logs, time split, evaluations) and move the progress line.

        The trainer's end-of-run summary and step 0 are not written.
        """
        if "train_runtime" in logs or step == 0:  # the summary at the end, not a step
            return
        row: dict = {"step": step}
        for k, v in logs.items():
            if k in self.KEEP or k.startswith(("rewards/", "eval/")):
                row[k.replace("completions/mean_length", "completion_length")] = v
        now = time.perf_counter()
        step_s = self._step_s
        if step_s is not None:
            row["step_seconds"] = round(step_s, 3)
            gen = self.timing.pop("generate_and_score_s", None)
            roll = self.timing.pop("rollout_s", None)
            if gen is not None:
                row["generation_seconds"] = round(gen - (roll or 0.0), 3)
                row["update_seconds"] = round(max(step_s - gen, 0.0), 3)
            if roll is not None:
                row["rollout_seconds"] = round(roll, 3)
                row["rollout_share"] = round(roll / step_s, 4) if step_s > 0 else None
        row.update({k: v for k, v in self.timing.items() if k.startswith("eval/")})
        self.timing.clear()
        append_jsonl(self.path, [row])
        if self._first_step is None:
            self._first_step, self._t0 = step, now - (step_s or 0.0)
        if self.progress:
            done = step - self._first_step + 1
            per = (now - self._t0) / max(done, 1)
            self.progress(step, self.max_steps, {"reward": row.get("reward", row.get("loss")), "s_per_step": per,
                                                 "eta_s": per * (self.max_steps - step)})


MARKERS = ("rxr_tiny.json", "rxr_base.json")  # what a model is (tiny, a converted pretrained base): its defaults


def model_markers(model: str, adapter: str | None = None) -> list[Path]:
    """The marker files a trained model inherits: the base folder's, else the starting adapter's."""
    out = []
    for name in MARKERS:
        for folder in (model, adapter):
            if folder and (Path(folder) / name).is_file():
                out.append(Path(folder) / name)
                break
    return out


def copy_markers(markers: list[Path], dest: Path) -> None:
    for m in markers:
        if m.parent.resolve() != dest.resolve():
            shutil.copyfile(m, dest / m.name)


def save_final(trainer, tok, cfg, summary: dict) -> dict:
    """The trained adapter (or model) and tokenizer in ``out``; ``out/merged`` with ``--merge``. Rank 0 writes."""
    from peft import PeftModel

    out = Path(cfg.out)
    model = trainer.model
    saved = {"out": str(out), "kind": "adapter" if isinstance(model, PeftModel) else "model"}
    rank, world = process_rank()
    if rank != 0:  # the other ranks hold the same weights; rank 0 writes them
        return saved | {"rank": rank, "world_size": world}
    model.save_pretrained(str(out))
    tok.save_pretrained(str(out))
    markers = model_markers(cfg.model, cfg.adapter)
    copy_markers(markers, out)
    if cfg.merge:
        merged_dir = out / "merged"
        merged = model.merge_and_unload() if saved["kind"] == "adapter" else model
        merged.save_pretrained(str(merged_dir))
        tok.save_pretrained(str(merged_dir))
        copy_markers(markers, merged_dir)
        saved["merged"] = str(merged_dir)
    write_json(out / "rxr_train.json", {"config": config_dict(cfg), **summary, **saved})
    return saved


def quiet(trainer) -> None:
    """Our step log and progress line replace the trainer's printed dicts and datasets' bars."""
    from transformers.trainer_callback import PrinterCallback, ProgressCallback

    trainer.remove_callback(PrinterCallback)
    trainer.remove_callback(ProgressCallback)


def quiet_datasets() -> None:
    """Turn off the datasets library's progress bars and transformers' logging below errors."""
    from transformers.utils import logging as hf_logging

    import datasets

    datasets.disable_progress_bars()
    hf_logging.set_verbosity_error()
