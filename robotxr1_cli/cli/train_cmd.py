"""rxr sft, grpo-mpc, grpo-decision, plot-training: options -> a config dataclass -> one core call."""

from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli.console import console, err_console

MODEL = typer.Option(None, "--model", help="Alias (qwen2.5-1.5b, qwen2.5-3b, qwen2.5-7b), hub id, or a model folder "
                     "(e.g. one `rxr init-tiny` or `rxr sft --full` wrote). Default: qwen2.5-3b.")
OUT = typer.Option(None, "--out", help="Run folder: metrics.jsonl, checkpoints/, tb/, and the trained adapter or model.")
CONFIG = typer.Option(None, "--config", help="YAML file of config fields (flags override it; unknown keys are an error).")
ADAPTER = typer.Option(None, "--adapter", help="LoRA adapter to start from (e.g. rxr sft's); training continues it.")
FULL = typer.Option(None, "--full/--lora", help="Train every weight instead of a LoRA adapter (how the tiny model learns).")
STEPS = typer.Option(None, "--max-steps", help="Optimizer steps.")
SAVE = typer.Option(None, "--save-steps", help="Checkpoint every K steps.")
RESUME = typer.Option(None, "--resume", help="Continue from the last checkpoint in --out (weights, optimizer, scheduler, RNG, step).")
LR = typer.Option(None, "--learning-rate", help="Peak learning rate.")
SEED = typer.Option(None, "--seed")
DEVICE = typer.Option(None, "--device", help="cpu or cuda (default: CUDA when available; bf16 there, fp32 on a CPU).")
BIT4 = typer.Option(None, "--load-in-4bit", help="QLoRA: 4-bit weights through bitsandbytes (CUDA only).")
MERGE = typer.Option(None, "--merge", help="Also write OUT/merged: the adapter merged into the model, for `rxr quantize`.")
RAG_K = typer.Option(None, "--rag-k", help="Memories retrieved into each prompt (0: none).")
WANDB = typer.Option(False, "--wandb", help="Also log to Weights & Biases (offline unless WANDB_API_KEY is set; never asks).")


def _progress(title: str, metric: str = "reward"):
    """A rich progress line: step, reward, seconds per step, ETA."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn(f"[bold]{title}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), console=err_console, transient=False)
    task = prog.add_task(title, total=1, info="loading")

    def update(step: int, total: int, info: dict) -> None:
        r = info.get("reward")
        txt = (f"{metric} {r:+.3f}  " if isinstance(r, (int, float)) else "") + \
              f"{info['s_per_step']:.1f} s/step  ETA {info['eta_s'] / 60:.1f} min"
        prog.update(task, completed=step, total=total, info=txt)

    return prog, update


def _report(res: dict) -> None:
    console.print(f"[bold]trained {res['steps']} steps[/] in {res['wall_seconds']:.0f} s; "
                  f"{res['kind']} in {res['out']}" + (f", merged model in {res['merged']}" if res.get("merged") else ""))
    console.print(f"metrics: {Path(res['out']) / 'metrics.jsonl'}   plots: rxr plot-training {res['out']}")


def _flags(**kw) -> dict:
    if kw.pop("wandb", False):
        kw["report_to"] = ("tensorboard", "wandb")
    return kw


def sft(
    dataset: list[Path] = typer.Option(..., "--dataset", help="Chat JSONL (rxr generate-sft-dataset) or ShareGPT JSON (upstream sets); repeat for several."),
    model: str = MODEL, out: str = OUT, config: Path = CONFIG, adapter: str = ADAPTER, full: bool = FULL,
    max_steps: int = STEPS, save_steps: int = SAVE, resume: bool = RESUME, learning_rate: float = LR,
    batch_size: int = typer.Option(None, "--batch-size", help="Conversations per device step (paper: 2)."),
    grad_accum: int = typer.Option(None, "--grad-accum", help="Gradient accumulation (paper: 4)."),
    lora_r: int = typer.Option(None, "--lora-r", help="LoRA rank (paper: 16)."),
    seed: int = SEED, device: str = DEVICE, load_in_4bit: bool = BIT4, merge: bool = MERGE, wandb: bool = WANDB,
):
    """Supervised fine-tuning (TRL SFTTrainer): LoRA by default, every weight with --full; loss on the answer only."""
    from robotxr1_cli.train.config import SFTRunConfig, build_config
    from robotxr1_cli.train.sft import run_sft

    cfg = build_config(SFTRunConfig, config, **_flags(
        datasets=tuple(str(d) for d in dataset), model=model, out=out or "runs/sft", adapter=adapter, full=full,
        max_steps=max_steps, save_steps=save_steps, resume=resume, learning_rate=learning_rate, batch_size=batch_size,
        grad_accum=grad_accum, lora_r=lora_r, seed=seed, device=device, load_in_4bit=load_in_4bit, merge=merge,
        wandb=wandb))
    prog, update = _progress("sft", "loss")
    with prog:
        res = run_sft(cfg, progress=update)
    console.print(f"train loss {res['train_loss']:.4f} on {res['rows']} conversations")
    _report(res)


def grpo_mpc(
    model: str = MODEL, out: str = OUT, config: Path = CONFIG, adapter: str = ADAPTER, full: bool = FULL,
    track: str = typer.Option(None, "--track", help="Track the training prompts drive on (paper: circle), or several comma-separated (circle,oval): every prompt once per track, each rewarded against that track's default drive."),
    eval_track: str = typer.Option(None, "--eval-track", help="Track of the B' evaluation every --eval-steps (paper: grand_tour)."),
    eval_steps: int = typer.Option(None, "--eval-steps", help="Evaluate B' every N steps (0: never)."),
    num_generations: int = typer.Option(None, "--num-generations", help="Answers sampled per prompt (paper: 4)."),
    max_completion_length: int = typer.Option(None, "--max-completion-length", help="Token budget of one answer (paper: 750)."),
    workers: int = typer.Option(None, "--workers", help="Rollout worker processes (default: all cores)."),
    max_steps: int = STEPS, save_steps: int = SAVE, resume: bool = RESUME, learning_rate: float = LR,
    seed: int = SEED, device: str = DEVICE, load_in_4bit: bool = BIT4, merge: bool = MERGE, rag_k: int = RAG_K,
    use_vllm: bool = typer.Option(None, "--use-vllm", help="Generate with vLLM in TRL's colocate mode (CUDA + vllm)."),
    wandb: bool = WANDB,
):
    """GRPO for the MPC role with closed-loop driving rewards: R_drive (rollouts) + R_fmt + R_param."""
    from robotxr1_cli.train.config import GRPOMPCConfig, build_config
    from robotxr1_cli.train.grpo import run_grpo_mpc

    cfg = build_config(GRPOMPCConfig, config, **_flags(
        model=model, out=out or "runs/grpo_mpc", adapter=adapter, full=full, track=track, eval_track=eval_track,
        eval_steps=eval_steps, num_generations=num_generations, max_completion_length=max_completion_length,
        workers=workers, max_steps=max_steps, save_steps=save_steps, resume=resume, learning_rate=learning_rate,
        seed=seed, device=device, load_in_4bit=load_in_4bit, merge=merge, rag_k=rag_k, use_vllm=use_vllm,
        wandb=wandb))
    prog, update = _progress("grpo-mpc")
    with prog:
        res = run_grpo_mpc(cfg, progress=update)
    console.print(f"{res['prompts']} training prompts, {res['rollout_workers']} rollout workers, "
                  f"{res['infra_failures']} infrastructure failures")
    _report(res)


def grpo_decision(
    model: str = MODEL, out: str = OUT, config: Path = CONFIG, adapter: str = ADAPTER, full: bool = FULL,
    dataset: str = typer.Option(None, "--dataset", help="Labelled windows (default: the shipped datasets/decision/train.jsonl)."),
    test_dataset: str = typer.Option(None, "--test-dataset", help="Windows for the accuracy every --eval-steps (default: the shipped datasets/decision/test.jsonl)."),
    eval_steps: int = typer.Option(None, "--eval-steps", help="Test accuracy every N steps (0: never)."),
    num_generations: int = typer.Option(None, "--num-generations", help="Answers sampled per prompt (paper: 8)."),
    max_completion_length: int = typer.Option(None, "--max-completion-length", help="Token budget of one answer (paper: 250)."),
    max_steps: int = STEPS, save_steps: int = SAVE, resume: bool = RESUME, learning_rate: float = LR,
    seed: int = SEED, device: str = DEVICE, load_in_4bit: bool = BIT4, merge: bool = MERGE, rag_k: int = RAG_K,
    use_vllm: bool = typer.Option(None, "--use-vllm", help="Generate with vLLM in TRL's colocate mode (CUDA + vllm)."),
    wandb: bool = WANDB,
):
    """GRPO for the decision role: R_accuracy against the rule labels + R_fmt."""
    from robotxr1_cli.train.config import GRPODecisionConfig, build_config
    from robotxr1_cli.train.grpo import run_grpo_decision

    cfg = build_config(GRPODecisionConfig, config, **_flags(
        model=model, out=out or "runs/grpo_decision", adapter=adapter, full=full, dataset=dataset,
        test_dataset=test_dataset, eval_steps=eval_steps, num_generations=num_generations,
        max_completion_length=max_completion_length, max_steps=max_steps, save_steps=save_steps, resume=resume,
        learning_rate=learning_rate, seed=seed, device=device, load_in_4bit=load_in_4bit, merge=merge, rag_k=rag_k,
        use_vllm=use_vllm, wandb=wandb))
    prog, update = _progress("grpo-decision")
    with prog:
        res = run_grpo_decision(cfg, progress=update)
    _report(res)


def plot_training(
    run: Path = typer.Argument(..., help="A run folder (the --out of rxr sft / grpo-mpc / grpo-decision)."),
    out: Path = typer.Option(None, "--out", help="Folder for the PNGs (default: RUN/plots)."),
):
    """Reward and completion-length curves (the paper's training figures) and evaluations, as PNG."""
    from robotxr1_cli.train.plots import plot_training as plot

    for p in plot(run, out):
        console.print(f"wrote {p}")
