"""The rxr command line: typer app, rich console, and the single error boundary.

Heavy imports (casadi, numpy, matplotlib) happen inside commands so that
``rxr --help`` stays fast.
"""

from __future__ import annotations

import os
import sys

import typer

from robotxr1_cli.cli import bench_cmd, data_cmd, deploy_cmd, eval_cmd, llm_cmd, recipes_cmd, tracks_cmd, train_cmd
from robotxr1_cli.cli.console import console, err_console

app = typer.Typer(
    name="rxr",
    help="Teach small language models to drive a robot car through closed-loop RL (RobotxR1).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# pipeline order: tracks -> data -> model -> evaluate -> deploy
app.add_typer(tracks_cmd.app, name="tracks")
app.command("generate-decision-dataset")(data_cmd.generate_decision_dataset)
app.command("oracle")(data_cmd.oracle)
app.command("generate-sft-dataset")(data_cmd.generate_sft_dataset)
app.command("init-tiny")(llm_cmd.init_tiny)
app.command("ask")(llm_cmd.ask)
app.command("sft")(train_cmd.sft)
app.command("grpo-mpc")(train_cmd.grpo_mpc)
app.command("grpo-decision")(train_cmd.grpo_decision)
app.command("plot-training")(train_cmd.plot_training)
app.command("tiny-pipeline")(recipes_cmd.tiny_pipeline)
app.command("tiny-judge")(recipes_cmd.tiny_judge)
app.command("trend")(recipes_cmd.trend)
app.command("results-index")(recipes_cmd.results_index)
app.command("eval-control")(eval_cmd.eval_control)
app.command("eval-decision")(eval_cmd.eval_decision)
app.command("audit-judge")(eval_cmd.audit_judge)
app.command("quantize")(llm_cmd.quantize)
app.command("serve")(llm_cmd.serve)
app.command("deploy-chat")(deploy_cmd.deploy_chat)
app.add_typer(bench_cmd.app, name="bench")

@app.callback()
def _root(version: bool = typer.Option(False, "--version", help="Print the version and exit.")):
    if version:
        from robotxr1_cli import __version__

        console.print(f"rxr {__version__}")
        raise typer.Exit()


def main() -> None:
    """Run the rxr app: an RxrError becomes a one-line message and exit status 1 (raised as is with RXR_DEBUG)."""
    from robotxr1_cli.cli.flags import rewrite
    from robotxr1_cli.errors import RxrError

    try:
        app(args=rewrite(sys.argv[1:], warn=lambda m: err_console.print(f"[yellow]{m}[/]")), standalone_mode=False)
    except RxrError as e:
        if os.environ.get("RXR_DEBUG"):
            raise
        from rich.markup import escape

        err_console.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False, soft_wrap=True)
        sys.exit(1)
    except KeyboardInterrupt:
        err_console.print("[red]interrupted[/]")
        sys.exit(130)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        sys.exit(1)
    except typer.TyperException as e:  # usage errors carry their own exit code (2)
        show = getattr(e, "show", None)
        if show:
            show()
        else:
            err_console.print(f"[bold red]error:[/] {e}")
        sys.exit(getattr(e, "exit_code", 2))
