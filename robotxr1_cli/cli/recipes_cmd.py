"""rxr tiny-pipeline: two recipes from an untrained model to quantized drivers, with the paper's tables."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import typer

from robotxr1_cli.cli.console import console


def _ints(flag: str, value: str | None) -> tuple[int, ...] | None:
    from robotxr1_cli.errors import BadConfig

    if value is None:
        return None
    try:
        out = tuple(int(s) for s in value.split(",") if s.strip())
    except ValueError:
        raise BadConfig(f"{flag} '{value}' must be comma-separated integers, e.g. 0,1,2") from None
    if not out:
        raise BadConfig(f"{flag} needs at least one value")
    return out


def tiny_pipeline(
    out: str = typer.Option("runs/tiny-pipeline", "--out", help="Run folder; results.json and report.md are written there."),
    budget: str = typer.Option("hour", "--budget", help="hour (both recipes, three seeds, within 60 minutes on 2 cores), long (the same recipes with 4-5x the SFT and 15-20x the GRPO steps, two validation tracks: a GPU, or an estimated 6-10 hours on 2 cores, from the hour's per-step times) or smoke (every stage in minutes; numbers mean nothing); the flags below override it."),
    recipes: str = typer.Option(None, "--recipes", help="paper (the paper's own SFT data, GRPO on Circle), rxr (rxr's best, chosen on validation) or both, comma-separated. [paper,rxr]"),
    seeds: str = typer.Option(None, "--seeds", help="GRPO seeds, comma-separated; the report gives mean ± sd. [0,1,2]"),
    teacher: str = typer.Option(None, "--teacher", help="Override every recipe's MPC SFT teacher: upstream (GPT-4o's answers, shipped in datasets/upstream_sft), memories, memories:varied, oracle (the oracle of --oracle-track) or oracle:FILE.json."),
    grpo_tracks: str = typer.Option(None, "--grpo-tracks", help="Override every recipe's grpo-mpc tracks, comma-separated; family:NAME:K adds K generated tracks (never the Grand Tour or a validation track)."),
    oracle_track: str = typer.Option(None, "--oracle-track", help="The oracle teacher's track. [oval]"),
    validation_tracks: str = typer.Option(None, "--validation-tracks", help="The held-out validation tracks (the first also gives the decision validation windows). [family:mixed:1:100]"),
    grpo_mpc_steps: int = typer.Option(None, "--grpo-mpc-steps", help="grpo-mpc steps per recipe and seed."),
    grpo_decision_steps: int = typer.Option(None, "--grpo-decision-steps", help="grpo-decision steps per seed."),
    sft_steps: int = typer.Option(None, "--sft-steps", help="SFT steps on the real prompt (after the short-prompt stage)."),
    decision_sft_steps: int = typer.Option(None, "--decision-sft-steps", help="Steps of the judges' own SFT stage (decision rows only, from the shared SFT); 0 turns it off. [150; long: 600]"),
    decision_sft_windows: int = typer.Option(None, "--decision-sft-windows", help="Decision windows of that stage (x 8 instructions), spread over the train set. [200; long: 800]"),
    decision_reasoning: str = typer.Option(None, "--decision-reasoning", help="How the judge stage's SFT answers reason: rules (the numbers each rule computes), columns (the table values each rule reads, then the numbers) or rule-only (no number). On validation none beat each instruction's majority label, so rules, the only one that reads the state, stays (docs/training.md). [rules]"),
    verify: bool = typer.Option(None, "--verify/--no-verify", help="Drive B' again with the digital twin for the Q5_K_M drivers. [on]"),
    publish: Path = typer.Option(None, "--publish", help="Also write tiny-pipeline.md and tiny-pipeline.json into this folder (make tiny-pipeline: docs/results)."),
    resume: bool = typer.Option(False, "--resume", help="Go on with an interrupted run in --out, started by the same rxr code with the same settings: keep every training stage it finished, go on from a cut-off stage's last checkpoint, train the rest; GGUFs and evaluations are made again. The report says what was kept."),
):
    """From an untrained tiny model to trained, quantized drivers on this CPU by two recipes, with the paper's tables."""
    from robotxr1_cli.recipes.config import PipelineConfig
    from robotxr1_cli.recipes.pipeline import run_tiny_pipeline

    cfg = PipelineConfig.for_budget(
        budget, out=out, seeds=_ints("--seeds", seeds),
        recipes=tuple(r.strip() for r in recipes.split(",") if r.strip()) if recipes is not None else None,
        grpo_mpc_steps=grpo_mpc_steps, grpo_decision_steps=grpo_decision_steps, sft_steps=sft_steps, teacher=teacher,
        grpo_tracks=grpo_tracks, oracle_track=oracle_track, validation_tracks=validation_tracks, verify=verify,
        decision_reasoning=decision_reasoning, decision_sft_steps=decision_sft_steps,
        decision_sft_windows=decision_sft_windows,
        publish=str(publish) if publish else None, command="rxr " + shlex.join(sys.argv[1:]))
    t = time.perf_counter()
    report = run_tiny_pipeline(cfg, say=lambda s: console.print(f"[bold]{time.perf_counter() - t:6.0f} s[/] {s}"),
                               resume=resume)
    console.print(f"wrote {report}" + (f", {publish}/tiny-pipeline.md and tiny-pipeline.json" if publish else ""))


def tiny_judge(
    out: str = typer.Option("runs/tiny-judge", "--out", help="Run folder; results.json and report.md are written there."),
    sft: Path = typer.Option(None, "--sft", help="The shared SFT model the judge stage starts from: a tiny-pipeline run's upstream/sft folder. Left out: the tiny model and that SFT are built here first (about 7 minutes on 2 cores)."),
    steps: int = typer.Option(800, "--steps", help="Steps of the judge's own SFT stage (decision rows only); 800 x 8 rows is one pass over 800 windows x 8 instructions."),
    windows: int = typer.Option(800, "--decision-sft-windows", help="Decision windows of that stage, spread over the shipped train set (it holds 800)."),
    save_every: int = typer.Option(200, "--save-every", help="A checkpoint every N steps; each is judged on the validation windows and the best one goes on."),
    seeds: str = typer.Option("0,1,2", "--seeds", help="grpo-decision seeds, comma-separated; the best on validation is tested."),
    grpo_decision_steps: int = typer.Option(8, "--grpo-decision-steps", help="grpo-decision steps per seed."),
    reasoning: str = typer.Option("rules", "--reasoning", help="How the judge stage's answers reason: rules, columns or rule-only (docs/training.md)."),
    balance: bool = typer.Option(True, "--balance/--no-balance", help="Give the judge stage each instruction's True and False rows equally often (the minority repeated); without it six instructions are True in one window of eight. --no-balance needs --calibrate-steps 0."),
    calibrate_steps: int = typer.Option(200, "--calibrate-steps", help="After the balanced stage: this many steps more on the natural rows, so the judge relearns each instruction's label prior; its checkpoints are candidates too. 0: none."),
    calibrate_lr: float = typer.Option(2e-4, "--calibrate-lr", help="Learning rate of that calibration stage."),
    calibrate_every: int = typer.Option(50, "--calibrate-every", help="A checkpoint every N calibration steps, each judged on the validation windows."),
    validation_track: str = typer.Option("family:mixed:1:100", "--validation-track", help="The held-out track the validation windows are driven on (never the Grand Tour)."),
    validation_per_style: int = typer.Option(6, "--validation-per-style", help="Validation windows per driving style (8 styles)."),
    eval_windows: int = typer.Option(None, "--eval-windows", help="Use N of the 200 test windows (a quick check; the paper's comparison needs all 200)."),
    publish: Path = typer.Option(None, "--publish", help="Also write tiny-judge.md and tiny-judge.json into this folder (docs/results/tiny-judge)."),
    resume: bool = typer.Option(False, "--resume", help="Go on with an interrupted run in --out, started by the same rxr code with the same settings: keep every training stage it finished, go on from a cut-off stage's last checkpoint, train the rest; GGUFs and evaluations are made again. The report says what was kept."),
):
    """The decision judge alone at a longer budget: judge-stage SFT on balanced rows, then calibration on the natural rows, every checkpoint judged; the checkpoint and the grpo-decision seed chosen on validation windows, then the test windows once (about an hour on 2 cores)."""
    from robotxr1_cli.recipes.judge import JudgeConfig, run_tiny_judge

    cfg = JudgeConfig(out=out, sft=str(sft) if sft else None, steps=steps, windows=windows, save_every=save_every,
                      seeds=_ints("--seeds", seeds) or (0,), grpo_decision_steps=grpo_decision_steps,
                      reasoning=reasoning, balance=balance, calibrate_steps=calibrate_steps,
                      calibrate_lr=calibrate_lr, calibrate_every=calibrate_every, validation_track=validation_track,
                      validation_per_style=validation_per_style, eval_windows=eval_windows,
                      publish=str(publish) if publish else None, command="rxr " + shlex.join(sys.argv[1:]))
    t = time.perf_counter()
    report = run_tiny_judge(cfg, say=lambda s: console.print(f"[bold]{time.perf_counter() - t:6.0f} s[/] {s}"),
                            resume=resume)
    console.print(f"wrote {report}" + (f", {publish}/tiny-judge.md and tiny-judge.json" if publish else ""))


def trend(
    runs: list[Path] = typer.Argument(..., help="Published tiny-pipeline.json files (rxr tiny-pipeline --publish), e.g. docs/results/tiny-pipeline.json docs/results/paper-grpo40/tiny-pipeline.json."),
    out: Path = typer.Option(Path("trend.md"), "--output", help="The Markdown file of the trend (the project's: docs/results/trend.md)."),
    plot: Path = typer.Option(None, "--plot", help="Also plot SFT+GRPO (mean ± sd) against grpo-mpc steps, B' and validation, as a PNG."),
    csv: Path = typer.Option(None, "--csv", help="Also write the rows as CSV."),
):
    """Published tiny-pipeline runs side by side, by training budget: does a longer budget move the paper's claims?"""
    from rich.table import Table

    from robotxr1_cli.files import write_csv
    from robotxr1_cli.recipes.trend import VERDICT, cell, write_trend

    rows = write_trend(list(runs), out, plot)
    if csv:
        write_csv(csv, rows)
    table = Table("recipe", "grpo-mpc steps", "judge steps", "B' SFT", "B' SFT+GRPO", "gain", "2 x spread", "helps",
                  "decision %")
    for r in rows:
        table.add_row(r["recipe"], str(r["grpo_mpc_steps"]), str(r["decision_sft_steps"]), cell(r["b_sft"]),
                      cell(r["b_grpo"], r["b_grpo_sd"]), cell(r["gain"]),
                      f"{r['twice_spread']:.1f}" if r["twice_spread"] is not None else "-",
                      VERDICT[r["closed_loop_helps"]], f"{r['decision']:.2f}" if r["decision"] is not None else "-")
    console.print(table)
    console.print(f"wrote {out}" + (f", {plot}" if plot else "") + (f", {csv}" if csv else ""))


def results_index(
    root: Path = typer.Argument(Path("docs/results"), help="Folder of published runs (each a JSON with commit and command)."),
    out: Path = typer.Option(None, "--output", help="The Markdown file of the index (default: ROOT/README.md)."),
):
    """Index every published run under ROOT (date, commit, command, headline figures) from the runs' own JSON."""
    from robotxr1_cli.files import atomic_path
    from robotxr1_cli.recipes.index import render_index

    if not root.is_dir():
        raise typer.BadParameter(f"{root} is not a folder; give the results folder, e.g. docs/results")
    text, n = render_index(root)
    out = out or root / "README.md"
    with atomic_path(out) as tmp:
        Path(tmp).write_text(text)
    console.print(f"wrote {out}: {n} published runs")
