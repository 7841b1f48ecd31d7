"""rxr deploy-chat: the terminal around deploy.session's ChatSession (a live panel, a line editor, or a script)."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import typer

from robotxr1_cli.cli import llm_opts as lo
from robotxr1_cli.cli.console import console

HELP_LINE = "type an instruction, or /params /reset /perturb /wait S /plot FILE /save FILE /quit"


def _panel(session, buffer: str, model_name: str):
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    from robotxr1_cli.params import DEFAULTS

    st = session.states[-1] if session.states else None
    top = Table.grid(padding=(0, 2))
    for _ in range(4):
        top.add_column()
    if st:
        req = session.requested_speed
        speed = f"{st['s_speed']:+.2f} m/s" + (f"  (asked {req:g})" if req is not None else "")
        top.add_row("t", f"{session.t:7.1f} s", "lap", f"{st['lap']}  s = {st['s']:.1f} m")
        top.add_row("speed", speed, "accel", f"ax {st['ax']:+.2f}  ay {st['ay']:+.2f} m/s²")
        top.add_row("raceline", f"{st['d']:+.2f} m", "centerline", f"{st['center_offset']:+.2f} m")
    params = Table(show_header=True, header_style="bold", box=None, padding=(0, 1))
    for k in DEFAULTS:
        params.add_column(k, justify="right")
    params.add_row(*[Text(f"{session.params[k]:g}", style="bold yellow" if abs(session.params[k] - DEFAULTS[k]) > 1e-9
                          else "dim") for k in DEFAULTS])
    lines = []
    a = session.last_answer
    if a is not None:
        perf = f"{a.latency_s:.2f} s" + (f", {a.tok_s:.0f} tok/s" if a.tok_s else "")
        got = "no usable parameters" if a.params is None else (", ".join(f"{k}={v:g}" for k, v in a.params.items()) or "defaults")
        lines.append(Text(f"answer ({perf}): {got}", style="green" if a.params is not None else "red"))
        for c in a.changes[:3]:
            lines.append(Text(f"  {'note' if a.kind == 'table' else 'parser'}: {c}", style="yellow"))
    for ev in [e for e in session.talk[-12:] if e["type"] != "answer"][-5:]:
        if ev["type"] == "instruction":
            lines.append(Text(f"[{ev['t']:.0f} s] you: {ev['text'][:100]}", style="cyan"))
        elif ev["type"] == "decision":
            ok = {True: "follows", False: "does NOT follow", None: "unclear"}[ev["answer"]]
            lines.append(Text(f"[{ev['t']:.0f} s] judge: {ok} — {ev['explanation'][:90]}", style="magenta"))
        elif ev["type"] == "verdict":
            lines.append(Text(f"[{ev['t']:.0f} s] twin ({ev['check_s']:.2f} s): "
                              f"{'applied, ' if ev['ok'] else 'REJECTED, '}{ev['reason'][:100]}",
                              style="green" if ev["ok"] else "bold red"))
        else:
            style = {"error": "bold red", "warning": "yellow"}.get(ev.get("level"), "white")
            lines.append(Text(f"[{ev['t']:.0f} s] {ev['text'][:120]}", style=style))
    pending = "  (thinking…)" if session.thinking else ""
    prompt = Text(f"> {buffer}", style="bold") + Text("▏" + pending, style="dim")
    return Panel(Group(top, Text(""), params, Text(""), *lines, Text(""), prompt, Text(HELP_LINE, style="dim")),
                 title=f"rxr deploy-chat — {model_name} on {session.track.name}", border_style="blue")


class _Keys:
    """Reads the keyboard without echo (a POSIX terminal) into a line buffer; Enter hands the line over."""

    def __init__(self):
        self.buffer, self.lines, self.quit = "", [], False
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        import termios
        import tty

        self._fd = sys.stdin.fileno()
        self._old = termios.tcgetattr(self._fd)
        tty.setcbreak(self._fd)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        import termios

        termios.tcsetattr(self._fd, termios.TCSADRAIN, self._old)

    def _run(self):
        import os

        while not self.quit:
            ch = os.read(self._fd, 1).decode("utf-8", "ignore")
            if ch in ("\r", "\n"):
                self.lines.append(self.buffer)
                self.buffer = ""
            elif ch in ("\x7f", "\b"):
                self.buffer = self.buffer[:-1]
            elif ch == "\x04":  # Ctrl-D
                self.lines.append("/quit")
            elif ch == "\x15":  # Ctrl-U
                self.buffer = ""
            elif ch.isprintable() and len(self.buffer) < 10_000:
                self.buffer += ch


class _Lines:
    """A piped stdin: whole lines."""

    def __init__(self):
        self.buffer, self.lines, self.quit = "", [], False
        threading.Thread(target=self._run, daemon=True).start()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        pass

    def _run(self):
        for line in sys.stdin:
            self.lines.append(line.rstrip("\n"))
        self.lines.append("/quit")


def deploy_chat(
    model: str = typer.Option("oracle", "--model", help=lo.MODEL_HELP + " default and oracle work before any training."),
    track: str = typer.Option("grand_tour", "--track", help="Track the car drives on."),
    speed: float = typer.Option(1.0, "--speed", help="Simulated time per wall second: 1 real time, X times real time, 0 as fast as the machine allows."),
    decision: bool = typer.Option(False, "--decision", help="Let the decision role check every few seconds whether the car follows the last instruction; if not, ask again with its explanation."),
    judge_model: str = typer.Option(None, "--judge-model", help="Model of the decision role (default: --model, which must then be a language model)."),
    decision_every: float = typer.Option(3.0, "--decision-every", help="Simulated seconds between decision checks."),
    script: Path = typer.Option(None, "--script", help="Feed the lines of this file (instructions and /commands), then quit."),
    log: Path = typer.Option(None, "--log", help="Write every event (instruction, answer, params, decision, 10 Hz state) as JSONL."),
    answer_timeout: float = typer.Option(120.0, "--answer-timeout", help="Wall seconds before a pending answer is given up."),
    verify: bool = typer.Option(True, "--verify/--no-verify", help="Drive every answer one lap ahead on a digital twin (a copy of the car and its MPC) before applying it; an answer that would hit a wall, break the solver, not reverse when asked, or, asked to drive on, drive backwards or barely move (below 0.25 m/s, or half the speed asked for) is rejected and the car keeps its parameters."),
    retry: int = typer.Option(0, "--retry", help="With --verify: ask the model again up to N times after a rejection, with the reason in the prompt."),
    adapter: str = lo.ADAPTER, rag_k: int = lo.RAG_K, rag_dir: str = lo.RAG_DIR, max_new_tokens: int = lo.MAX_NEW,
    temperature: float = lo.TEMPERATURE, no_grammar: bool = lo.NO_GRAMMAR, device: str = lo.DEVICE,
    dtype: str = lo.DTYPE, timeout: float = lo.TIMEOUT,
):
    """Talk to the car while it drives: each instruction re-tunes the running MPC (the paper's on-car chat)."""
    from rich.live import Live

    from robotxr1_cli.deploy.answerers import answerer_for
    from robotxr1_cli.deploy.commands import handle
    from robotxr1_cli.deploy.session import ChatConfig, ChatSession
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.llm.backends import load_backend
    from robotxr1_cli.llm.roles import DecisionJudge
    from robotxr1_cli.modelspec import require_llm
    from robotxr1_cli.sources import resolve_source

    if speed < 0:
        raise BadConfig(f"--speed must be 0 (as fast as possible) or more, got {speed}")
    opts = lo.make_options(adapter, rag_k, rag_dir, max_new_tokens, temperature, no_grammar, device, dtype, timeout)
    judge = None
    if decision:
        spec = judge_model or model
        require_llm(spec, "--decision (the decision role; pass --judge-model)")
        judge = DecisionJudge(load_backend(spec, opts), opts)
    with console.status(f"loading {model}"):
        answerer = answerer_for(resolve_source(model, opts, track=track))
    if retry and not verify:
        raise BadConfig("--retry asks again after a twin rejection; it needs --verify")
    session = ChatSession(answerer, ChatConfig(track=track, decision_every_s=decision_every,
                                               answer_timeout_s=answer_timeout, verify=verify, retries=retry),
                          judge=judge, log=log)
    try:
        if script:
            if not script.is_file():
                raise BadConfig(f"--script {script} not found")
            _run_script(session, script, speed)
        else:
            reader = _Keys() if sys.stdin.isatty() else _Lines()
            with reader, Live(get_renderable=lambda: _panel(session, reader.buffer, answerer.name), console=console,
                              refresh_per_second=4, transient=False, redirect_stderr=False):
                _interactive(session, reader, speed, handle)
    finally:
        session.close()
    s = session.summary()
    console.print(f"session ended at t = {s['t']:.1f} s simulated" + (f"; log: {log}" if log else ""))


def _run_script(session, script: Path, speed: float) -> None:
    from robotxr1_cli.deploy.commands import run_script

    shown = 0

    def show():
        nonlocal shown
        for ev in session.events[shown:]:
            if ev["type"] == "instruction":
                console.print(f"[cyan][{ev['t']:6.1f} s] you:[/] {ev['text']}")
            elif ev["type"] == "answer":
                got = "no usable parameters" if ev["params"] is None else (
                    ", ".join(f"{k}={v:g}" for k, v in ev["params"].items()) or "the defaults")
                console.print(f"[green][{ev['t']:6.1f} s] {session.answerer.name}:[/] {got}  ({ev['latency_s']:.2f} s)")
            elif ev["type"] == "decision":
                console.print(f"[magenta][{ev['t']:6.1f} s] judge:[/] {ev['answer']} — {ev['explanation'][:100]}")
            elif ev["type"] == "verdict":
                style, what = ("green", "applied") if ev["ok"] else ("bold red", "rejected")
                console.print(f"[{style}][{ev['t']:6.1f} s] twin:[/] {what} ({ev['reason']}; checked in {ev['check_s']:.2f} s)")
            elif ev["type"] == "message" and not ev["text"].startswith("rejected the answer:"):
                console.print(f"[yellow][{ev['t']:6.1f} s][/] {ev['text']}")
            elif ev["type"] == "params" and ev["why"] in ("/params", "perturb: the paper's oscillating start"):
                console.print(f"[{ev['t']:6.1f} s] params ({ev['why']}): " + ", ".join(f"{k}={v:g}" for k, v in ev["params"].items()))
        shown = len(session.events)

    def line_by_line():
        for line in script.read_text().splitlines():
            yield line
            show()
            if session.states and line.startswith("/wait"):
                st = session.states[-1]
                console.print(f"[dim][{session.t:6.1f} s] lap {st['lap']}  speed {st['s_speed']:+.2f} m/s  "
                              f"raceline {st['d']:+.2f} m[/]")

    run_script(session, line_by_line(), realtime=speed)
    show()


def _interactive(session, reader, speed: float, handle) -> None:
    period = 1.0 / session.sim.cfg.control_hz
    t0, sim0 = time.perf_counter(), session.t
    while True:
        while reader.lines:
            line = reader.lines.pop(0)
            if not handle(session, line, None, speed if speed > 0 else 0.0):
                reader.quit = True
                return
            t0, sim0 = time.perf_counter(), session.t
        session.step()
        if speed > 0:
            ahead = (session.t - sim0) / speed - (time.perf_counter() - t0)
            time.sleep(max(0.0, ahead))
        elif session.t % 1.0 < period:  # as fast as possible, but let the panel and the keyboard breathe
            time.sleep(0.001)
