"""deploy-chat's input: one line at a time, an instruction or a /command, and a script of them."""

from __future__ import annotations

from robotxr1_cli.deploy.session import ChatSession


def run_script(session: ChatSession, lines, on_event=None, realtime: float = 0.0) -> None:
    """Feed lines (instructions and /commands) to a session, as deploy-chat --script does."""
    for line in lines:
        if not handle(session, line, on_event, realtime):
            break


def handle(session: ChatSession, line: str, on_event=None, realtime: float = 0.0) -> bool:
    """One line of input; False on /quit."""
    line = line.strip()
    if not line:
        return True
    if not line.startswith("/"):
        session.say(line)
        session.settle_answers(realtime, on_event)
        return True
    cmd, _, arg = line.partition(" ")
    arg = arg.strip()
    if cmd == "/quit":
        return False
    if cmd == "/params":
        session.emit("params", params=session.params, why="/params")
    elif cmd == "/reset":
        session.reset()
    elif cmd == "/perturb":
        session.perturb()
    elif cmd == "/wait":
        try:
            seconds = float(arg)
        except ValueError:
            session.message("/wait takes seconds, e.g. /wait 10", "error")
            return True
        if not 0 < seconds <= 3600:
            session.message("/wait takes 0 to 3600 seconds", "error")
            return True
        session.wait(seconds, realtime, on_event)
    elif cmd in ("/plot", "/save"):
        if not arg:
            session.message(f"{cmd} takes a file name, e.g. {cmd} {'drive.png' if cmd == '/plot' else 'session.json'}",
                            "error")
            return True
        try:
            p = session.plot(arg) if cmd == "/plot" else session.save(arg)
            session.message(f"wrote {p}")
        except OSError as e:
            session.message(f"cannot write {arg}: {e.strerror}", "error")
    else:
        session.message(f"unknown command {cmd[:30]}; use /params /reset /perturb /wait S /plot FILE /save FILE /quit",
                        "error")
    return True
