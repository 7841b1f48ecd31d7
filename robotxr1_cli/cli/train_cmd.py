"""rxr sft, grpo-mpc, grpo-decision, plot-training: options -> a config dataclass -> one core call.

The trainers' options are not declared here: ``config_command`` builds each from the fields of its config
dataclass (``train/config.py``, ``opt(default, help)``), the way TRL derives its command line from its
dataclasses. Every option defaults to "not given", so a YAML file (``--config``) and the tiny-model
defaults fill in what the flags leave out.
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from pathlib import Path

import typer

from robotxr1_cli.cli.console import console, err_console
from robotxr1_cli.train.config import (
    SMOLLM2_DEFAULTS,
    TINY_DEFAULTS,
    GRPODecisionConfig,
    GRPOMPCConfig,
    SFTRunConfig,
    TrainCommon,
    field_help,
)

CONFIG_HELP = "YAML file of config fields (flags override it; unknown keys are an error)."
WANDB_HELP = "Also log to Weights & Biases (offline unless WANDB_API_KEY is set; never asks)."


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


def _cli_type(hint):
    """The option type typer parses for a config field's type (``X | None`` -> X)."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _option(cls: type, f: dataclasses.Field, hint) -> inspect.Parameter:
    text, flag = field_help(cls, f.name)
    default = f.default
    tiny = TINY_DEFAULTS.get(cls, {}).get(f.name)
    smol = SMOLLM2_DEFAULTS.get(cls, {}).get(f.name)
    if "default:" not in text and default not in (None, False):
        text += (f" (default: {default}" + (f"; tiny model: {tiny}" if tiny is not None else "")
                 + (f"; smollm2-135m: {smol}" if smol is not None else "") + ")")
    info = typer.Option(None, flag or "--" + f.name.replace("_", "-"), help=text, show_default=False)
    return inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, default=info, annotation=_cli_type(hint))


def config_command(cls: type[TrainCommon], run, title: str, metric: str, report, extra: tuple[inspect.Parameter, ...] = (),
                   doc: str = ""):
    """A typer command whose options are ``cls.CLI_OPTIONS``, ``--config``, ``--wandb`` and ``extra``.

    The command builds ``cls`` with ``build_config`` (YAML < flags < tiny defaults), runs ``run(cfg,
    progress=...)`` under a progress line, and prints ``report(result)``.
    """
    from robotxr1_cli.train.config import build_config

    hints = typing.get_type_hints(cls)
    by_name = {f.name: f for f in dataclasses.fields(cls)}
    params = list(extra) + [_option(cls, by_name[n], hints[n]) for n in cls.CLI_OPTIONS]
    params += [inspect.Parameter("config", inspect.Parameter.KEYWORD_ONLY, annotation=Path,
                                 default=typer.Option(None, "--config", help=CONFIG_HELP)),
               inspect.Parameter("wandb", inspect.Parameter.KEYWORD_ONLY, annotation=bool,
                                 default=typer.Option(False, "--wandb", help=WANDB_HELP))]

    def command(**kw):
        config, wandb = kw.pop("config"), kw.pop("wandb")
        if wandb:
            kw["report_to"] = ("tensorboard", "wandb")
        kw = {k: tuple(str(x) for x in v) if isinstance(v, list) else v for k, v in kw.items()}
        cfg = build_config(cls, config, **kw)
        prog, update = _progress(title, metric)
        with prog:
            res = run(cfg, progress=update)
        report(res)
        _report(res)

    command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
    command.__annotations__ = {p.name: p.annotation for p in params}
    command.__doc__ = doc
    command.__name__ = title.replace("-", "_")
    return command


def _sft(cfg, progress):
    from robotxr1_cli.train.sft import run_sft

    return run_sft(cfg, progress=progress)


def _grpo_mpc(cfg, progress):
    from robotxr1_cli.train.grpo import run_grpo_mpc

    return run_grpo_mpc(cfg, progress=progress)


def _grpo_decision(cfg, progress):
    from robotxr1_cli.train.grpo import run_grpo_decision

    return run_grpo_decision(cfg, progress=progress)


def _datasets_param() -> inspect.Parameter:
    info = typer.Option(None, "--dataset", help="Chat JSONL (rxr generate-sft-dataset) or ShareGPT JSON (upstream sets); "
                        "repeat for several (or datasets: in --config). Required.")
    return inspect.Parameter("datasets", inspect.Parameter.KEYWORD_ONLY, default=info, annotation=list[Path])


sft = config_command(
    SFTRunConfig, _sft, "sft", "loss", extra=(_datasets_param(),),
    report=lambda res: console.print(f"train loss {res['train_loss']:.4f} on {res['rows']} conversations"),
    doc="Supervised fine-tuning (TRL SFTTrainer): LoRA by default, every weight with --full; loss on the answer only.")
grpo_mpc = config_command(
    GRPOMPCConfig, _grpo_mpc, "grpo-mpc", "reward",
    report=lambda res: console.print(f"{res['prompts']} training prompts, {res['rollout_workers']} rollout workers, "
                                     f"{res['infra_failures']} infrastructure failures"),
    doc="GRPO for the MPC role with closed-loop driving rewards: R_drive (rollouts) + R_fmt + R_param.")
grpo_decision = config_command(
    GRPODecisionConfig, _grpo_decision, "grpo-decision", "reward", report=lambda res: None,
    doc="GRPO for the decision role: R_accuracy against the rule labels + R_fmt.")


def plot_training(
    run: Path = typer.Argument(..., help="A run folder (the --out of rxr sft / grpo-mpc / grpo-decision)."),
    out: Path = typer.Option(None, "--out", help="Folder for the PNGs (default: RUN/plots)."),
):
    """Reward and completion-length curves (the paper's training figures) and evaluations, as PNG."""
    from robotxr1_cli.train.plots import plot_training as plot

    for p in plot(run, out):
        console.print(f"wrote {p}")
