from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli.console import console

app = typer.Typer(help="Benchmarks that print figures and ratios.", no_args_is_help=True)


def _show(title: str, out: dict, json_out: Path | None) -> None:
    from rich.table import Table

    from robotxr1_cli.io import write_json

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
    """MPC solve time, solver failures, real-time factor of one 25 s rollout, rollouts/s with all workers."""
    from robotxr1_cli.bench import bench_sim

    with console.status("benchmarking simulator + MPC ..."):
        out = bench_sim(track, workers)
    _show(f"rxr bench sim ({track})", out, json_out)


@app.command()
def random(
    n: int = typer.Option(500, "--n", help="Number of random parameter sets."),
    track: str = typer.Option("grand_tour", "--track"),
    workers: int = typer.Option(None, "--workers"),
    seed: int = typer.Option(0, "--seed"),
    json_out: Path = typer.Option(None, "--json"),
):
    """Robustness: rollouts with parameters drawn over the full ranges; counts crashes, solver failures, non-finite metrics."""
    from robotxr1_cli.bench import bench_random
    from robotxr1_cli.cli.console import progress_bar

    with progress_bar("random rollouts", total=n) as bar:
        out = bench_random(n, track, workers, seed, progress=bar.advance_to)
    _show(f"rxr bench random ({track})", out, json_out)
