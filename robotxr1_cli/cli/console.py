from rich.console import Console

console = Console()
err_console = Console(stderr=True)


def progress_bar(description: str, total: int):
    """A rich progress bar; use as a context manager, call ``advance_to(n)``."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    console=err_console, transient=True)
    task = prog.add_task(description, total=total)
    def advance_to(n: int, total: int | None = None, description: str | None = None) -> None:
        prog.update(task, completed=n, total=total or None, description=description or None)

    prog.advance_to = advance_to  # type: ignore[attr-defined]
    return prog


def say_oracle(oracle) -> None:
    """Name the oracle file a command reads: the user's cache, or the results rxr ships."""
    note = "  (shipped with rxr; `rxr oracle` makes your own)" if oracle.shipped else ""
    console.print(f"oracle results: {oracle.path}{note}")
