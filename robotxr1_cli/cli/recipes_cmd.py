"""rxr tiny-pipeline: two recipes from an untrained model to quantized drivers, with the paper's tables."""

from __future__ import annotations

import dataclasses
import inspect
import shlex
import sys
import time
import typing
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


def _shown(value) -> str:
    return ",".join(str(v) for v in value) if isinstance(value, tuple) else str(value)


def _config_options(cls: type, budgets: dict[str, dict] | None) -> list[inspect.Parameter]:
    """One typer option per ``cls.CLI_OPTIONS`` field, its help from the field's ``opt`` with its default (and each
    named budget's, where one changes it). Tuple fields take comma-separated values; with ``budgets`` every default
    is None (the budget fills it in)."""
    from robotxr1_cli.cli.train_cmd import _cli_type
    from robotxr1_cli.train.config import field_help

    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    params = []
    for name in getattr(cls, "CLI_OPTIONS"):
        text, flag = field_help(cls, name)
        default = fields[name].default
        shown = [_shown(default)] + [f"{b}: {_shown(v[name])}" for b, v in (budgets or {}).items() if name in v]
        if default is not None:
            text += f" (default: {'; '.join(shown)})"
        kind = _cli_type(hints[name])
        kind = str if typing.get_origin(kind) is tuple else kind
        value = None if budgets is not None else _shown(default) if isinstance(default, tuple) else default
        info = typer.Option(value, flag or "--" + name.replace("_", "-"), help=text, show_default=False)
        params.append(inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=info, annotation=kind))
    return params


def _config_fields(cls: type, kw: dict) -> dict:
    """The typer values as ``cls`` fields: comma-separated tuples split (integers checked), None left out."""
    hints = typing.get_type_hints(cls)
    out = {}
    for name, value in kw.items():
        if value is None:
            continue
        args = typing.get_args(hints[name])
        if typing.get_origin(hints[name]) is tuple:
            value = _ints("--" + name.replace("_", "-"), value) if args[0] is int else \
                tuple(v.strip() for v in value.split(",") if v.strip())
        out[name] = value
    return out


def _say(t: float):
    return lambda s: console.print(f"[bold]{time.perf_counter() - t:6.0f} s[/] {s}")


def _budget_param() -> inspect.Parameter:
    return inspect.Parameter("budget", inspect.Parameter.KEYWORD_ONLY, annotation=str, default=typer.Option(
        "hour", "--budget", help="hour (both recipes, three seeds, within 60 minutes on 2 cores), long (the same "
        "recipes with 4-5x the SFT and 15-20x the GRPO steps, two validation tracks: a GPU, or an estimated 6-10 hours "
        "on 2 cores, from the hour's per-step times) or smoke (every stage in minutes; numbers mean nothing); the "
        "flags below override it."))


def _resume_param() -> inspect.Parameter:
    return inspect.Parameter("resume", inspect.Parameter.KEYWORD_ONLY, annotation=bool, default=typer.Option(
        False, "--resume", help="Go on with an interrupted run in --out, started by the same rxr code with the same "
        "settings: keep every training stage it finished, go on from a cut-off stage's last checkpoint, train the "
        "rest; GGUFs and evaluations are made again. The report says what was kept."))


def _command(params: list[inspect.Parameter], body, doc: str, name: str):
    body.__signature__ = inspect.Signature(params)
    body.__annotations__ = {p.name: p.annotation for p in params}
    body.__doc__, body.__name__ = doc, name
    return body


def _tiny_pipeline_command():
    from robotxr1_cli.recipes.config import BUDGETS, PipelineConfig

    def run(budget: str, resume: bool, **kw):
        from robotxr1_cli.recipes.pipeline import run_tiny_pipeline

        cfg = PipelineConfig.for_budget(budget, **_config_fields(PipelineConfig, kw),
                                        command="rxr " + shlex.join(sys.argv[1:]))
        report = run_tiny_pipeline(cfg, say=_say(time.perf_counter()), resume=resume)
        console.print(f"wrote {report}" + (f", {cfg.publish}/tiny-pipeline.md and tiny-pipeline.json"
                                           if cfg.publish else ""))

    params = [_budget_param()] + _config_options(PipelineConfig, {k: v for k, v in BUDGETS.items() if v}) + [
        _resume_param()]
    return _command(params, run, "From an untrained tiny model to trained, quantized drivers on this CPU by two "
                    "recipes, with the paper's tables.", "tiny_pipeline")


def _tiny_judge_command():
    from robotxr1_cli.recipes.config import JudgeConfig

    def run(resume: bool, **kw):
        from robotxr1_cli.recipes.judge import run_tiny_judge

        cfg = JudgeConfig(**_config_fields(JudgeConfig, kw), command="rxr " + shlex.join(sys.argv[1:]))
        report = run_tiny_judge(cfg, say=_say(time.perf_counter()), resume=resume)
        console.print(f"wrote {report}" + (f", {cfg.publish}/tiny-judge.md and tiny-judge.json" if cfg.publish else ""))

    return _command(_config_options(JudgeConfig, None) + [_resume_param()], run, "The decision judge alone at a "
                    "longer budget: judge-stage SFT on balanced rows, then calibration on the natural rows, every "
                    "checkpoint judged; the checkpoint and the grpo-decision seed chosen on validation windows, then "
                    "the test windows once (about an hour on 2 cores).", "tiny_judge")


tiny_pipeline = _tiny_pipeline_command()
tiny_judge = _tiny_judge_command()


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
