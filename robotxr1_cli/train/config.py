"""One config dataclass per trainer, with the paper's training settings as defaults.

A YAML file (``--config``) sets fields, command-line flags override it, and
an unknown key is an error that lists the valid ones. The tiny model
(``rxr init-tiny``) gets tiny defaults of its own where the paper's would
not fit a CPU: they apply to fields neither the file nor a flag set.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.files import read_config_file
from robotxr1_cli.paths import TEST_WINDOWS, TRAIN_WINDOWS

GRPO_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


def track_list(spec: str) -> tuple[str, ...]:
    """``"circle, oval"`` -> ``("circle", "oval")``: the comma-separated training tracks of grpo-mpc; an item
    ``family:NAME:K[:START]`` stands for K generated tracks of a family (``env.families``)."""
    from robotxr1_cli.env.families import expand

    return tuple(name for t in spec.split(",") for name in expand(t.strip()))


def vllm_mode(spec: str | None) -> tuple[str, str | None] | None:
    """``--vllm`` read: None (no vLLM), ("colocate", None) or ("server", URL or None); BadConfig for anything else."""
    if spec is None:
        return None
    if spec == "colocate":
        return "colocate", None
    if spec == "server" or spec.startswith("server:"):
        url = spec[len("server:"):] or None
        if url is not None and not url.startswith(("http://", "https://")):
            raise BadConfig(f"--vllm server:URL needs an http(s) URL, got '{url}' (e.g. server:http://gpu2:8000)")
        return "server", url
    raise BadConfig(f"unknown --vllm '{spec}'; use colocate, server or server:URL")


def opt(default, help: str, flag: str | None = None):
    """A config field that is also a command-line option: its help text (and flag, when not --NAME) live here only.

    ``cli/train_cmd.py`` builds each trainer's options from these fields; a subclass that changes a default
    redeclares the field plainly and keeps the help of the class that declared it (``field_help``).
    """
    return field(default=default, metadata={"help": help, **({"flag": flag} if flag else {})})


def field_help(cls: type, name: str) -> tuple[str, str | None]:
    """(help, flag) of a config field, from the nearest class in ``cls``'s MRO that declared it with ``opt``."""
    for klass in cls.__mro__:
        f = getattr(klass, "__dataclass_fields__", {}).get(name)
        if f is not None and "help" in f.metadata:
            return f.metadata["help"], f.metadata.get("flag")
    raise KeyError(f"{cls.__name__}.{name} has no help: declare it with opt(...)")


@dataclass
class TrainCommon:
    """What every trainer shares: model, run folder, LoRA or full training, optimiser schedule, checkpoints, RAG."""

    CLI_OPTIONS: ClassVar[tuple[str, ...]] = ()  # the fields a command exposes, in --help order

    model: str = opt("qwen2.5-3b", "Alias (qwen2.5-1.5b, qwen2.5-3b, qwen2.5-7b; smollm2-135m, offline from its package), hub id, or a model folder (e.g. one "
                     "`rxr init-tiny` or `rxr sft --full` wrote).")
    out: str = opt("runs/train", "Run folder: metrics.jsonl, checkpoints/, tb/, and the trained adapter or model.")
    adapter: str | None = opt(None, "LoRA adapter to start from (e.g. rxr sft's); training continues it.")
    full: bool = opt(False, "Train every weight instead of a LoRA adapter (how the tiny model learns).", "--full/--lora")
    lora_r: int = opt(16, "LoRA rank.")
    lora_alpha: int = 16
    lora_dropout: float = 0.0
    lora_targets: tuple[str, ...] = GRPO_TARGETS
    learning_rate: float = opt(2e-4, "Peak learning rate.")
    max_steps: int = opt(150, "Optimizer steps.")
    save_steps: int = opt(50, "Checkpoint every K steps.")
    keep_checkpoints: int = 3  # the newest N checkpoints stay on disk; 0 keeps every one (rxr tiny-judge judges each)
    logging_steps: int = 1
    warmup_steps: int = 0
    warmup_ratio: float = 0.0
    weight_decay: float = 0.01
    lr_scheduler: str = "linear"
    max_grad_norm: float = 1.0
    seed: int = opt(0, "Seed of data order, sampling and initialisation.")
    device: str | None = opt(None, "cpu or cuda (default: CUDA when available; bf16 there, fp32 on a CPU).")
    load_in_4bit: bool = opt(False, "QLoRA: 4-bit weights through bitsandbytes (CUDA only).", "--load-in-4bit")
    bf16: bool | None = opt(None, "bf16 mixed precision (default: on CUDA where supported, off on a CPU; --bf16 on a "
                            "CPU runs autocast, --no-bf16 keeps fp32 everywhere).", "--bf16/--no-bf16")
    gradient_checkpointing: bool | None = opt(
        None, "Recompute activations in the backward pass to save memory (default: on CUDA, as TRL does; off on a "
        "CPU, where memory is plenty and the recomputation costs a forward pass per step).",
        "--gradient-checkpointing/--no-gradient-checkpointing")
    report_to: tuple[str, ...] = ("tensorboard",)  # add "wandb" to log there too (never interactive)
    resume: bool = opt(False, "Continue from the last checkpoint in --out (weights, optimizer, scheduler, RNG, step).",
                       "--resume")
    merge: bool = opt(False, "Also write OUT/merged: the adapter merged into the model, for `rxr quantize`.", "--merge")
    rag_k: int = opt(5, "Memories retrieved into each prompt (0: none).")
    rag_dir: str | None = None

    def check(self) -> None:
        """Raise BadConfig on a setting out of range; with wandb in ``report_to``, set its mode (offline without key)."""
        if self.keep_checkpoints < 0:
            raise BadConfig("keep_checkpoints must be at least 0 (0 keeps every checkpoint)")
        if self.max_steps < 1:
            raise BadConfig(f"max_steps must be at least 1, got {self.max_steps}")
        if self.save_steps < 1:
            raise BadConfig(f"save_steps must be at least 1, got {self.save_steps}")
        if self.learning_rate <= 0:
            raise BadConfig(f"learning_rate must be positive, got {self.learning_rate}")
        if self.lora_r < 1 and not self.full:
            raise BadConfig(f"lora_r must be at least 1, got {self.lora_r}")
        if self.rag_k < 0:
            raise BadConfig(f"rag_k must be 0 (off) or more, got {self.rag_k}")
        if self.full and self.adapter:
            raise BadConfig("--full trains every weight; an --adapter applies to LoRA training only "
                            "(merge it first with `rxr sft --merge`)")
        if "wandb" in self.report_to:
            os.environ.setdefault("WANDB_MODE", "offline" if not os.environ.get("WANDB_API_KEY") else "online")
            os.environ.setdefault("WANDB_SILENT", "true")


@dataclass
class SFTRunConfig(TrainCommon):
    """``rxr sft``: LoRA r 16 / alpha 16, lr 2e-4, 150 steps, batch 2 x grad-accum 4, warm-up 5, wd 0.01, linear."""

    CLI_OPTIONS: ClassVar[tuple[str, ...]] = (
        "model", "out", "adapter", "full", "max_steps", "save_steps", "resume", "learning_rate", "batch_size",
        "grad_accum", "lora_r", "seed", "device", "load_in_4bit", "bf16", "gradient_checkpointing", "merge")

    out: str = "runs/sft"
    datasets: tuple[str, ...] = ()
    batch_size: int = opt(2, "Conversations per device step.")
    grad_accum: int = opt(4, "Gradient accumulation steps.")
    warmup_steps: int = 5
    max_length: int = 2048
    epochs: float = 1.0  # upper bound; max_steps normally ends training first

    def check(self) -> None:
        """The common checks, plus at least one dataset and batch size and gradient accumulation of at least 1."""
        super().check()
        if not self.datasets:
            raise BadConfig("rxr sft needs --dataset FILE (chat JSONL from generate-sft-dataset, or ShareGPT JSON)")
        if self.batch_size < 1 or self.grad_accum < 1:
            raise BadConfig("--batch-size and --grad-accum must be at least 1")


@dataclass
class GRPORunConfig(TrainCommon):
    """The GRPO settings shared by both roles: LoRA r 64 / alpha 64 on q,k,v,o,gate,up,down, lr 5e-6,
    Adam betas 0.9 / 0.99, weight decay 0.1, warm-up ratio 0.1, cosine, max grad norm 0.1."""

    lora_r: int = 64
    lora_alpha: int = 64
    learning_rate: float = 5e-6
    weight_decay: float = 0.1
    warmup_ratio: float = 0.1
    lr_scheduler: str = "cosine"
    max_grad_norm: float = 0.1
    adam_beta1: float = 0.9
    adam_beta2: float = 0.99
    num_generations: int = opt(4, "Answers sampled per prompt.")
    prompts_per_step: int = 1  # the paper's batch 1: one prompt and its group per optimizer step
    max_completion_length: int = opt(750, "Token budget of one answer.")
    temperature: float = 1.0
    beta: float = 0.0  # KL weight (0: no reference model, TRL's default)
    vllm: str | None = opt(None, "Generate with vLLM through TRL (CUDA + pip install 'robotxr1-cli\\[vllm]'): colocate "
                           "(in the trainer's GPU), or server[:URL] (a `trl vllm-serve` on another GPU; default "
                           "http://localhost:8000).")
    eval_steps: int = opt(50, "Evaluate every N steps (0: never).")

    def check(self) -> None:
        """The common checks, plus at least 2 generations and 1 prompt per step, and ``eval_steps`` of 0 or more."""
        super().check()
        if self.num_generations < 2:
            raise BadConfig(f"GRPO needs at least 2 generations per prompt to compare them, got {self.num_generations}")
        if self.prompts_per_step < 1:
            raise BadConfig(f"prompts_per_step must be at least 1, got {self.prompts_per_step}")
        if self.eval_steps < 0:
            raise BadConfig(f"eval_steps must be 0 (never) or more, got {self.eval_steps}")
        vllm_mode(self.vllm)  # a bad --vllm fails here, before anything loads

    @property
    def use_vllm(self) -> bool:
        return self.vllm is not None


@dataclass
class GRPOMPCConfig(GRPORunConfig):
    """``rxr grpo-mpc``: 4 generations, 750 completion tokens, 750 steps; rollouts on Circle, B' on the Grand Tour."""

    CLI_OPTIONS: ClassVar[tuple[str, ...]] = (
        "model", "out", "adapter", "full", "track", "eval_track", "eval_steps", "num_generations",
        "max_completion_length", "workers", "max_steps", "save_steps", "resume", "learning_rate", "seed", "device",
        "load_in_4bit", "bf16", "gradient_checkpointing", "merge", "rag_k", "vllm", "rollouts", "smooth_metric")

    out: str = "runs/grpo_mpc"
    max_steps: int = 750
    track: str = opt("circle", "Track the training prompts drive on (paper: circle), or several comma-separated "
                     "(circle,oval): every prompt once per track, each rewarded against that track's default drive; "
                     "family:NAME:K adds K generated tracks of a family (hairpins, chicanes, sweepers, mixed).")
    eval_track: str = opt("grand_tour", "Track of the B' evaluation every --eval-steps (paper: grand_tour).")
    phrasings: int = 50  # generated phrasings per behaviour, beside B (never B')
    workers: int | None = opt(None, "Rollout worker processes (default: all cores, shared between the ranks of a "
                              "multi-process launch).")
    rollouts: str = opt("local", "Where rollouts run: local (worker processes here) or ray[:ADDRESS] (Ray actors; "
                        "ADDRESS auto or HOST:PORT joins a cluster; pip install 'robotxr1-cli\\[ray]').")
    smooth_metric: str = opt("E_S_imu", "E_S convention that scores smoothing in the training reward: E_S_imu (the "
                             "raw IMU with v_x times yaw rate, as upstream trained; it ranks a smoothing answer above "
                             "doing nothing on Circle), or E_S (the evaluation table's), E_S_lat, E_S_ax.")
    rollout_timeout: float = 120.0  # seconds for one batch of rollouts before it counts as an infrastructure failure
    drive_floor: float = -4.0  # R_drive = max(improvement, floor); also what an unparseable answer scores

    @property
    def tracks(self) -> tuple[str, ...]:
        return track_list(self.track)

    def check(self) -> None:
        """The GRPO checks, plus distinct training tracks; every training and evaluation track must be found."""
        from robotxr1_cli.env.families import ensure
        from robotxr1_cli.env.tracks import find_track_file

        super().check()
        if any(not t for t in self.tracks) or len(set(self.tracks)) != len(self.tracks):
            raise BadConfig(f"--track '{self.track}' must name one track or several distinct ones, comma-separated "
                            "(e.g. circle,oval or circle,family:mixed:4)")
        from robotxr1_cli.train.rewards import SMOOTH_METRICS

        if self.smooth_metric not in SMOOTH_METRICS:
            raise BadConfig(f"unknown --smooth-metric '{self.smooth_metric}'; use one of {', '.join(SMOOTH_METRICS)}")
        ensure(self.tracks + (self.eval_track,))  # generated family tracks are written on first use
        for t in self.tracks + (self.eval_track,):
            find_track_file(t)  # an unknown track fails here, before a model loads, naming the known ones
        from robotxr1_cli.env.ray_pool import require_ray, rollouts_spec

        if rollouts_spec(self.rollouts)[0] == "ray":
            require_ray()


@dataclass
class GRPODecisionConfig(GRPORunConfig):
    """``rxr grpo-decision``: 8 generations, 250 completion tokens, 800 steps; test accuracy every eval_steps."""

    CLI_OPTIONS: ClassVar[tuple[str, ...]] = (
        "model", "out", "adapter", "full", "dataset", "test_dataset", "eval_steps", "num_generations",
        "max_completion_length", "max_steps", "save_steps", "resume", "learning_rate", "seed", "device", "load_in_4bit",
        "bf16", "gradient_checkpointing", "merge", "rag_k", "vllm")

    out: str = "runs/grpo_decision"
    max_steps: int = 800
    num_generations: int = 8
    max_completion_length: int = 250
    dataset: str = opt(str(TRAIN_WINDOWS), "Labelled windows (default: the shipped datasets/decision/train.jsonl).")
    test_dataset: str = opt(str(TEST_WINDOWS), "Windows for the accuracy every --eval-steps (default: the shipped "
                            "datasets/decision/test.jsonl).")
    windows: int | None = None  # use N training windows spread over the file (None: all)
    eval_windows: int = 25  # test windows in each evaluation (x 8 instructions)


# The tiny model learns from scratch: bigger steps, short completions, fewer of them.
TINY_DEFAULTS: dict[type, dict] = {
    SFTRunConfig: {"learning_rate": 1e-3, "max_steps": 300, "batch_size": 8, "grad_accum": 1, "warmup_steps": 10,
                   "max_length": 1024, "lora_r": 16, "lora_alpha": 32},
    # beta: without the KL term, lr 2e-4 turned the tiny model's sampled answers to garbage within 30 steps
    GRPOMPCConfig: {"learning_rate": 2e-4, "beta": 0.04, "max_steps": 40, "max_completion_length": 96, "phrasings": 20,
                    "eval_steps": 20, "save_steps": 10, "lora_r": 16, "lora_alpha": 32, "warmup_ratio": 0.05},
    GRPODecisionConfig: {"learning_rate": 2e-4, "max_steps": 40, "max_completion_length": 64, "num_generations": 4,
                         "eval_steps": 20, "save_steps": 10, "windows": 200, "eval_windows": 10, "lora_r": 16,
                         "lora_alpha": 32, "warmup_ratio": 0.05},
}


# SmolLM2-135M (``--model smollm2-135m``) is pretrained: LoRA at a higher rate than the paper's 3B, answers and
# groups sized for a CPU (a GRPO step of 4 answers of 160 tokens is about 80 s on 2 cores in fp32).
SMOLLM2_DEFAULTS: dict[type, dict] = {
    SFTRunConfig: {"learning_rate": 1e-3, "max_steps": 150, "batch_size": 4, "grad_accum": 2, "warmup_steps": 5,
                   "max_length": 1536, "lora_r": 16, "lora_alpha": 32},
    GRPOMPCConfig: {"learning_rate": 2e-5, "beta": 0.04, "max_steps": 40, "max_completion_length": 160,
                    "phrasings": 20, "eval_steps": 0, "save_steps": 10, "lora_r": 16, "lora_alpha": 32,
                    "warmup_ratio": 0.05},
    GRPODecisionConfig: {"learning_rate": 2e-5, "max_steps": 40, "max_completion_length": 96, "num_generations": 4,
                         "eval_steps": 0, "save_steps": 10, "windows": 200, "eval_windows": 10, "lora_r": 16,
                         "lora_alpha": 32, "warmup_ratio": 0.05},
}
PROFILE_DEFAULTS: dict[str, dict[type, dict]] = {"tiny": TINY_DEFAULTS, "smollm2": SMOLLM2_DEFAULTS}


def is_tiny(model: str) -> bool:
    """A folder written by ``rxr init-tiny`` (or trained from one)."""
    return (Path(model) / "rxr_tiny.json").is_file()


def profile(model: str, adapter: str | None = None) -> str | None:
    """The defaults profile of a model folder (or of the adapter trained on it): tiny, smollm2, or None (the
    paper's settings)."""
    from robotxr1_cli.llm.pretrained import base_profile

    if is_tiny(model):
        return "tiny"
    return base_profile(model) or (base_profile(adapter) if adapter else None)


def build_config(cls: type, file: str | Path | None = None, **flags):
    """``cls`` from a YAML file, then the flags that were given (None: not given), then tiny defaults."""
    names = {f.name for f in dataclasses.fields(cls)}
    given: dict = {}
    if file:
        raw = read_config_file(file, "config file", fmt="yaml") or {}
        if not isinstance(raw, dict):
            raise BadConfig(f"config file {file} must map field names to values")
        unknown = sorted(set(raw) - names)
        if unknown:
            raise BadConfig(f"config file {file}: unknown keys {unknown}; valid keys: {', '.join(sorted(names))}")
        given.update(raw)
    unknown = sorted(set(flags) - names)
    if unknown:
        raise BadConfig(f"unknown options {unknown}")
    given.update({k: v for k, v in flags.items() if v is not None})
    from robotxr1_cli.llm.pretrained import resolve

    model = given["model"] = resolve(str(given.get("model", getattr(cls, "model", None))),
                                     say=lambda m: print(m, file=sys.stderr))
    prof = profile(model, given.get("adapter"))
    if prof is not None:
        for k, v in PROFILE_DEFAULTS[prof].get(cls, {}).items():
            given.setdefault(k, v)
    for k, v in list(given.items()):
        if isinstance(v, list):
            given[k] = tuple(v)
    cfg = cls(**given)
    cfg.check()
    return cfg


def config_dict(cfg) -> dict:
    """The config as a plain dict, tuples as lists (what a run folder records)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()}
