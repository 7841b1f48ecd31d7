"""rxr tiny-pipeline: the recipe from an untrained model to a quantized driver, with the paper's tables."""

from __future__ import annotations

import time

import typer

from robotxr1_cli.cli.console import console


def tiny_pipeline(
    out: str = typer.Option("runs/tiny-pipeline", "--out", help="Run folder; report.md is written there."),
    budget: str = typer.Option("full", "--budget", help="full (the README's report, about 2 h on 2 cores) or smoke (every stage in minutes; numbers mean nothing); the flags below override it."),
    seeds: str = typer.Option(None, "--seeds", help="GRPO seeds (comma separated); the report gives mean and spread. [full: 0,1]"),
    grpo_mpc_steps: int = typer.Option(None, "--grpo-mpc-steps", help="grpo-mpc steps per seed. [full: 100]"),
    grpo_decision_steps: int = typer.Option(None, "--grpo-decision-steps", help="grpo-decision steps per seed. [full: 60]"),
    sft_steps: int = typer.Option(None, "--sft-steps", help="SFT steps on the real prompt (after the short-prompt stage). [full: 500]"),
    grpo_tracks: str = typer.Option(None, "--grpo-tracks", help="grpo-mpc training tracks, comma-separated (the paper: circle alone; Circle's steady default drive ranks smoothing answers below doing nothing). [full: circle,oval]"),
    teacher: str = typer.Option(None, "--teacher", help="MPC SFT teacher: memories (the middles of the ranges the memories give), memories:varied (each value drawn inside its range), oracle, or upstream (the paper's own GPT-4o answers, shipped in datasets/upstream_sft; no teacher row on B'). [full: memories]"),
):
    """From an untrained tiny model to a trained, quantized driver on this CPU, with the paper's tables."""
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.recipes.config import PipelineConfig
    from robotxr1_cli.recipes.pipeline import run_tiny_pipeline

    seed_list = None
    if seeds is not None:
        try:
            seed_list = tuple(int(s) for s in seeds.split(",") if s.strip())
        except ValueError:
            raise BadConfig(f"--seeds '{seeds}' must be comma-separated integers, e.g. 0,1") from None
        if not seed_list:
            raise BadConfig("--seeds needs at least one seed")
    cfg = PipelineConfig.for_budget(budget, out=out, seeds=seed_list, grpo_mpc_steps=grpo_mpc_steps,
                                    grpo_decision_steps=grpo_decision_steps, sft_steps=sft_steps, teacher=teacher,
                                    grpo_tracks=grpo_tracks)
    t = time.perf_counter()
    report = run_tiny_pipeline(cfg, say=lambda s: console.print(f"[bold]{time.perf_counter() - t:6.0f} s[/] {s}"))
    console.print(f"wrote {report}")
