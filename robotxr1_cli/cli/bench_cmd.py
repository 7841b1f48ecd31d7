from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli.console import console

app = typer.Typer(help="Benchmarks that print figures and ratios.", no_args_is_help=True)


def _show(title: str, out: dict, json_out: Path | None) -> None:
    from rich.table import Table

    from robotxr1_cli.files import write_json

    t = Table(title=title)
    t.add_column("figure")
    t.add_column("value", justify="right")
    for k, v in out.items():
        t.add_row(k, str(v))
    console.print(t)
    if json_out:
        write_json(json_out, out)
        console.print(f"wrote {json_out}")


@app.command()
def sim(
    track: str = typer.Option("grand_tour", "--track"),
    workers: int = typer.Option(None, "--workers", help="Worker processes for rollouts/s (default: all cores)."),
    json_out: Path = typer.Option(None, "--json", help="Write the figures as JSON."),
):
    """MPC solve time, solver failures, real-time factor of one 25 s rollout, rollouts/s with all workers, the twin's check time."""
    from robotxr1_cli.eval.bench import bench_sim

    with console.status("benchmarking simulator + MPC ..."):
        out = bench_sim(track, workers)
    _show(f"rxr bench sim ({track})", out, json_out)


@app.command()
def rollouts(
    n: int = typer.Option(16, "--n", help="Rollouts per engine (distinct parameter sets, training protocol)."),
    track: str = typer.Option("grand_tour", "--track"),
    workers: int = typer.Option(None, "--workers", help="Worker processes / Ray actors (default: all cores)."),
    engine: list[str] = typer.Option(["local", "ray"], "--engine", help="local and/or ray; Ray is skipped, and said so, when not installed."),
    run: Path = typer.Option(None, "--run", help="A grpo-mpc run folder: also print its mean per-step split (generation, rollouts, update)."),
    json_out: Path = typer.Option(None, "--json"),
):
    """Rollouts per second on the local process pool and on Ray actors, in one run, with their ratio."""
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.eval.bench import bench_rollouts

    bad = [e for e in engine if e not in ("local", "ray")]
    if bad:
        raise BadConfig(f"unknown --engine '{bad[0]}'; use local or ray")
    with console.status("benchmarking rollout engines ..."):
        out = bench_rollouts(n, track, workers, tuple(engine), str(run) if run else None)
    _show(f"rxr bench rollouts ({track})", out, json_out)


@app.command()
def random(
    n: int = typer.Option(500, "--n", help="Number of random parameter sets."),
    track: str = typer.Option("grand_tour", "--track"),
    workers: int = typer.Option(None, "--workers"),
    seed: int = typer.Option(0, "--seed"),
    json_out: Path = typer.Option(None, "--json"),
):
    """Robustness: rollouts with parameters drawn over the full ranges; counts crashes, solver failures, non-finite metrics."""
    from robotxr1_cli.cli.console import progress_bar
    from robotxr1_cli.eval.bench import bench_random

    with progress_bar("random rollouts", total=n) as bar:
        out = bench_random(n, track, workers, seed, progress=bar.advance_to)
    _show(f"rxr bench random ({track})", out, json_out)


@app.command()
def inference(
    model: list[str] = typer.Option(..., "--model", help="Model to measure; repeat for a side-by-side table (the first is the reference)."),
    prompts: int = typer.Option(5, "--prompts", help="B' prompts per model."),
    new_tokens: int = typer.Option(64, "--new-tokens", help="Tokens generated per prompt (EOS suppressed)."),
    rag_k: int = typer.Option(5, "--rag-k", help="Memories in each prompt."),
    threads: int = typer.Option(None, "--threads", help="CPU threads (default: all cores)."),
    json_out: Path = typer.Option(None, "--json", help="Write the figures as JSON."),
):
    """Prompt tokens/s, generated tokens/s, latency and peak memory, several models side by side (the paper's compute table)."""
    from rich.table import Table

    from robotxr1_cli.cli.console import progress_bar
    from robotxr1_cli.eval.bench_llm import bench_inference
    from robotxr1_cli.files import write_json

    with progress_bar("models", total=len(model)) as bar:
        out = bench_inference(model, prompts, new_tokens, rag_k, threads, progress=bar.advance_to)
    t = Table(title=f"rxr bench inference ({prompts} prompts, {new_tokens} new tokens)")
    cols = [("model", "model"), ("prompt\ntok/s", "prompt_tok_s"), ("gen\ntok/s", "gen_tok_s"), ("TTFT\ns", "ttft_s"),
            ("latency\ns", "latency_s"), ("peak\nMB", "peak_rss_mb"), ("gen\nx", "gen_speedup_vs_first"),
            ("latency\nx", "latency_ratio_vs_first")]
    for c, _ in cols:
        t.add_column(c, justify="left" if c == "model" else "right", overflow="fold")
    for r in out["models"]:
        t.add_row(Path(r["model"]).name or r["model"], *[f"{r[k]:g}" if isinstance(r[k], (int, float)) else str(r[k]) for _, k in cols[1:]])
    console.print(t)
    if json_out:
        write_json(json_out, out)
        console.print(f"wrote {json_out}")
