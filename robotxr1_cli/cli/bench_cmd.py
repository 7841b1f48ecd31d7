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
def qp(
    track: str = typer.Option("grand_tour", "--track"),
    solver: list[str] = typer.Option(["hpipm", "hpipm-direct", "osqp", "qpoases", "proxqp"], "--solver",
                                     help="QP solvers inside CasADi to compare (repeat it): hpipm (through CasADi's "
                                          "conic, the reference), hpipm-direct (the same HPIPM called directly, "
                                          "the MPC's when built), osqp, qpoases, proxqp."),
    per_set: int = typer.Option(150, "--per-set", help="QPs recorded from each of the 4 parameter sets' rollouts."),
    json_out: Path = typer.Option(None, "--json", help="Write the figures as JSON."),
):
    """QP solvers on the same MPC QPs (recorded from rollouts): time per QP, failures, distance from HPIPM's answer."""
    from rich.table import Table

    from robotxr1_cli.eval.bench import bench_qp
    from robotxr1_cli.files import write_json

    with console.status("recording QPs and solving them with each solver ..."):
        out = bench_qp(track, tuple(solver), per_set)
    t = Table(title=f"rxr bench qp ({track}, {out['qps']} QPs from {out['parameter_sets']} parameter sets)")
    cols = ("solver", "ms_median", "ms_p95", "speed_vs_hpipm", "failures", "within_1e-3", "dx_median", "dx_max")
    for col in cols:
        t.add_column(col.replace("_", " "), justify="left" if col == "solver" else "right")
    for r in out["solvers"]:
        t.add_row(*[f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k]) for k in cols])
    console.print(t)
    if json_out:
        write_json(json_out, out)
        console.print(f"wrote {json_out}")


@app.command()
def rollouts(
    n: int = typer.Option(16, "--n", help="Rollouts per engine (distinct parameter sets, training protocol)."),
    track: str = typer.Option("grand_tour", "--track"),
    workers: int = typer.Option(None, "--workers", help="Worker processes / Ray actors (default: all cores)."),
    engine: list[str] = typer.Option(["local", "ray"], "--engine", help="local and/or ray; Ray is skipped, and said so, when not installed."),
    run: Path = typer.Option(None, "--run", help="A grpo-mpc run folder: also print its mean per-step split (generation, rollouts, update)."),
    json_out: Path = typer.Option(None, "--json", help="Write the figures as JSON."),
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
    json_out: Path = typer.Option(None, "--json", help="Write the figures as JSON."),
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
    prompts: int = typer.Option(5, "--limit", help="B' prompts per model."),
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


@app.command("smooth-reward")
def smooth_reward(
    track: list[str] = typer.Option(["circle", "oval", "family:mixed:4"], "--track",
                                    help="Tracks to drive on (repeat it; family:NAME:K adds generated ones)."),
    workers: int = typer.Option(None, "--workers"),
    protocol: str = typer.Option("train", "--protocol", help="train (what grpo-mpc scores) or paper."),
    json_out: Path = typer.Option(None, "--json", help="Write the figures as JSON."),
):
    """Which E_S convention ranks "drive smoothly" answers as a driver would, as a training reward, per track."""
    from rich.table import Table

    from robotxr1_cli.eval.bench import SMOOTH_CONVENTIONS, bench_smooth_reward
    from robotxr1_cli.files import write_json
    from robotxr1_cli.train.config import track_list

    tracks = tuple(n for t in track for n in track_list(t))
    with console.status(f"driving {len(tracks)} tracks ..."):
        out = bench_smooth_reward(tracks, workers, protocol)
    t = Table(title=f"smoothing answers' improvement % over the default, per E_S convention ({protocol} protocol)")
    t.add_column("track")
    for c in SMOOTH_CONVENTIONS:
        t.add_column(f"{c}: smoothing / harder / crawl", justify="right")
    for name in tracks:
        cells = []
        for c in SMOOTH_CONVENTIONS:
            v = next(v for v in out["verdicts"] if v["track"] == name and v["convention"] == c)
            i = v["improvement_pct"]
            cells.append(" / ".join("-" if i[a] is None else f"{i[a]:+.0f}" for a in ("smoothing", "harder", "crawl"))
                         + ("" if v["ranks_like_a_driver"] else " ✗"))
        t.add_row(name, *cells)
    console.print(t)
    console.print("tracks ranked as a driver would (smoothing better than the default, harder not): "
                  + ", ".join(f"{c} {n}/{len(tracks)}" for c, n in out["tracks_ranked_like_a_driver"].items()))
    if json_out:
        write_json(json_out, out)
        console.print(f"wrote {json_out}")
