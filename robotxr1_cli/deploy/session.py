"""A chat with the car while it drives: the session logic of ``rxr deploy-chat``, without any UI.

What answers (``deploy.answerers``) and how a line of input is read (``deploy.commands``) live apart.
The simulator and MPC drive continuously; an instruction goes to the MPC
role in a background thread and its parsed parameters are applied to the
running MPC when the answer arrives, so driving never waits for the model.
A slow, hanging or failing backend leaves the car on its last parameters.
With a judge (the decision role), every ``decision_every_s`` simulated
seconds the latest window of states is checked against the last
instruction; when the car does not follow it, the MPC role is asked again
with the judge's explanation (upstream's main loop).

With ``verify`` (the default) every answer is first driven on a digital twin (``env.twin``) from the car's
state at the time the answer arrived, one lap ahead, while the car drives on; an answer the twin sees
hitting a wall, failing the solver, or not reversing when asked is rejected with the reason, the car keeps
its parameters, and with ``retries`` the model is asked again with the reason in its prompt.

This is also the loop a real robot integration would reuse: replace the
simulator step with the car's odometry and the command with its drive.
Every event is kept with the simulated time ``t`` and, with a log path,
written to JSONL as it happens.
"""

from __future__ import annotations

import json
import re
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robotxr1_cli.datagen.labels import RATE_HZ, make_window, window_sample
from robotxr1_cli.deploy.answerers import Answer
from robotxr1_cli.env.behaviours import requested_speed
from robotxr1_cli.env.metrics import rmse
from robotxr1_cli.env.rollout import drive, make_mpc, start_mpc
from robotxr1_cli.env.sim.simulator import COL, SimConfig, Simulator
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.env.twin import DigitalTwin, TwinConfig, Verdict, intent_of_instruction, rejection_feedback, with_feedback
from robotxr1_cli.errors import BadConfig, RxrError
from robotxr1_cli.files import write_json
from robotxr1_cli.llm.roles import DecisionJudge
from robotxr1_cli.params import DEFAULTS, clamp

PERTURB = {"qalpha": 0.0, "track_safety_margin": 1.0}  # the paper's oscillating start
STATE_HZ = float(RATE_HZ)  # the state log, and the judge's windows, at the training windows' rate
MAX_INSTRUCTION = 2000  # characters an instruction keeps (the rest is cut, and the session says so)


@dataclass
class ChatConfig:
    """Settings of a chat session: track, judge period and window (simulated s), answer timeout (wall s), seed."""

    track: str = "grand_tour"
    decision_every_s: float = 3.0  # with a judge: simulated seconds between checks
    window_s: float = 1.2  # the state window a check reads (12 samples at 10 Hz, the longest the judge saw in training)
    answer_timeout_s: float = 120.0  # wall seconds before a pending answer is given up
    seed: int = 0
    verify: bool = True  # drive each answer on the digital twin before it reaches the car
    retries: int = 0  # a rejected answer: ask the model again this many times, with the reason
    twin: TwinConfig | None = None  # the check's horizon (default: one lap ahead, at most 30 s)

    def __post_init__(self):
        if self.decision_every_s <= 0 or self.window_s <= 0:
            raise BadConfig("--decision-every and the window must be positive")
        if self.retries < 0:
            raise BadConfig(f"--retry must be 0 or more, got {self.retries}")


@dataclass
class _Pending:
    """What the background thread works on: an answer, a decision check or a twin check."""

    future: Future
    text: str  # the instruction
    started: float  # wall time it was submitted
    kind: str  # "mpc" | "decision" | "verify"
    answer: Answer | None = None  # verify: the answer under check


class ChatSession:
    """The running car, the pending answer, the applied parameters and the event log."""

    def __init__(self, answerer, cfg: ChatConfig | None = None, judge: DecisionJudge | None = None,
                 log: str | Path | None = None):
        self.cfg = cfg or ChatConfig()
        self.answerer, self.judge = answerer, judge
        self.track = load_track(self.cfg.track)
        self.sim = Simulator(self.track, SimConfig(seed=self.cfg.seed))
        self.mpc = make_mpc(self.track, self.sim.vp)
        self.events: list[dict] = []
        self.talk: list[dict] = []  # the events a person reads: instructions, answers, decisions, messages
        self.states: list[dict] = []  # 10 Hz
        self.history: list[np.ndarray] = []  # x, y at 10 Hz, for /plot
        self._log = open(log, "a") if log else None
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="rxr-chat-model")
        self._pending: _Pending | None = None
        self.twin = DigitalTwin(self.track, self.cfg.twin) if self.cfg.verify else None
        self._retries_left = 0
        self.last_verdict: Verdict | None = None
        self._lock = threading.Lock()
        self.instruction: str | None = None
        self.requested_speed: float | None = None
        self.last_answer: Answer | None = None
        self._next_check: float | None = None
        self._queued: tuple | None = None
        self.closed = False
        self.reset()

    # ----- events ---------------------------------------------------------
    @property
    def t(self) -> float:
        return self.sim.time

    def emit(self, kind: str, **data) -> dict:
        """Record an event stamped with simulated time; chat kinds also go to ``talk``; all go to the log, if any."""
        ev = {"type": kind, "t": round(self.t, 3), **data}
        with self._lock:
            self.events.append(ev)
            if kind in ("instruction", "answer", "decision", "message", "verdict"):
                self.talk.append(ev)
            if self._log:
                self._log.write(json.dumps(ev) + "\n")
                self._log.flush()
        return ev

    def message(self, text: str, level: str = "info") -> dict:
        return self.emit("message", text=text, level=level)

    # ----- driving --------------------------------------------------------
    def reset(self) -> None:
        """Defaults, the car back on the raceline at its start."""
        s0 = self.track.straight_start()
        self.sim.reset(s=s0, v=float(np.clip(self.track.vref_at(s0), DEFAULTS["v_min"], DEFAULTS["v_max"])))
        self.mpc.reset()
        self.params = start_mpc(self.mpc, self.sim.frenet_state(), {})
        self.requested_speed = None
        self._state_every = int(round(self.sim.cfg.control_hz / STATE_HZ)) or 1
        self._k = 0
        self.emit("params", params=self.params, why="reset")

    def apply(self, params: dict, why: str) -> None:
        """Run the MPC with these parameters (over the defaults) from the next step on."""
        full = dict(DEFAULTS) | {k: clamp(k, v) for k, v in params.items() if k in DEFAULTS}
        self.mpc.set_params(full)
        self.params = full
        self.emit("params", params=full, why=why)

    def step(self) -> None:
        """One control period (50 ms), then whatever the background answers brought."""
        if self.sim.collided:  # the race stack's simulator stops the car at a wall; the session puts it back
            self.message("the car hit a wall: back on the raceline with the current parameters", "warning")
            params = dict(self.params)
            self.reset()
            self.apply(params, "after the crash")
        drive(self.sim, self.mpc, 1)
        self.sim.samples = self.sim.samples[-10:]  # a session runs for hours: keep only the newest samples
        self._k += 1
        if self._k % self._state_every == 0:
            self._record_state()
        self._collect()
        if self.judge and self.instruction and self._pending is None and self._next_check is not None \
                and self.t >= self._next_check:
            self._next_check = self.t + self.cfg.decision_every_s
            self._ask("decision", self.instruction)

    def _record_state(self) -> None:
        row = self.sim.samples[-1] if self.sim.samples else None
        if row is None:
            return
        s, d = round(float(row[COL["s"]]), 3), round(float(row[COL["d"]]), 3)
        dl, dr = self.track.wall_distances(s, d)
        st: dict = window_sample(s=s, d=d, s_speed=row[COL["s_speed"]], d_speed=row[COL["d_speed"]], d_left=dl, d_right=dr)
        st |= {"ax": round(float(row[COL["ax"]]), 3), "ay": round(float(row[COL["ay"]]), 3), "lap": int(self.sim.laps),
               "crashed": bool(row[COL["collision"]] > 0)}
        st["center_offset"] = round(st["d"] - float(self.track.center_offset_at(st["s"])), 3)
        self.states.append(st)
        self.history.append(np.array([row[COL["x"]], row[COL["y"]]]))
        self.emit("state", **{k: st[k] for k in ("s", "d", "s_speed", "d_speed", "ax", "ay", "lap", "crashed")})

    def wait(self, seconds: float, realtime: float = 0.0, on_step=None) -> None:
        """Let ``seconds`` of simulated time pass; ``realtime`` x real time (0: as fast as the machine allows)."""
        steps = int(round(seconds * self.sim.cfg.control_hz))
        t0, sim0 = time.perf_counter(), self.t
        for _ in range(steps):
            self.step()
            if on_step:
                on_step()
            if realtime > 0:
                ahead = (self.t - sim0) / realtime - (time.perf_counter() - t0)
                if ahead > 0:
                    time.sleep(ahead)

    # ----- the models -----------------------------------------------------
    def say(self, text: str) -> None:
        """A human instruction: answered in the background; the car drives on meanwhile."""
        text = "".join(c for c in text if c.isprintable() or c == " ").strip()
        if not text:
            return
        if len(text) > MAX_INSTRUCTION:
            self.message(f"instruction cut to its first {MAX_INSTRUCTION} characters", "warning")
            text = text[:MAX_INSTRUCTION]
        self.emit("instruction", text=text)
        self.instruction = text
        self.requested_speed = requested_speed(text)
        self._next_check = self.t + self.cfg.decision_every_s
        self._retries_left = self.cfg.retries
        if self._pending is not None:
            self.message("a previous answer is still pending; this instruction waits for it", "warning")
        self._ask("mpc", text)

    def _ask(self, kind: str, text: str, feedback: str | None = None) -> None:
        if self._pending is not None:
            self._queued = (kind, text, feedback)
            return
        if kind == "mpc":
            prompt = text if not feedback else with_feedback(text, feedback)
            fut = self._pool.submit(self.answerer.answer, prompt)
        else:
            fut = self._pool.submit(self._judge, text)
        self._pending = _Pending(fut, text, time.perf_counter(), kind)

    def _verify(self, text: str, answer: Answer) -> None:
        """Check an answer on the twin from the car's state now; the verdict is taken in ``_take_answer``."""
        assert self.twin is not None and answer.params is not None
        params = {k: clamp(k, v) for k, v in answer.params.items() if k in DEFAULTS}  # over the defaults, as apply()
        fut = self._pool.submit(self.twin.check, self.sim.snapshot(), self.mpc.snapshot(), params,
                                intent_of_instruction(text))
        self._pending = _Pending(fut, text, time.perf_counter(), "verify", answer)

    def _judge(self, text: str) -> dict:
        n = max(3, int(round(self.cfg.window_s * STATE_HZ)))
        recent = self.states[-n:]
        window = make_window([window_sample(**s) for s in recent], crashed=any(s["crashed"] for s in recent))
        assert self.judge is not None, "_judge runs only in a session with a decision role"
        verdict = self.judge.judge_many([(text, window)])[0]
        rec = self.judge.records[-1]
        m = re.search(r"<explanation>(.*?)</explanation>", rec["completion"], re.S)
        return {"answer": verdict, "explanation": (m.group(1).strip() if m else rec["completion"][:300]),
                "latency_s": rec["seconds"]}

    def _collect(self) -> None:
        if self._pending is None:
            return
        self._take_answer()
        if self._queued and self._pending is None:  # also after a timeout or a failed answer
            queued, self._queued = self._queued, None
            self._ask(*queued)

    def _take_answer(self) -> None:
        """The pending answer, if it is in (or overdue): emitted, applied, or given up with a message."""
        assert self._pending is not None
        p = self._pending
        fut, text, started, kind = p.future, p.text, p.started, p.kind
        if not fut.done():
            if time.perf_counter() - started > self.cfg.answer_timeout_s:
                self.message(f"no answer after {self.cfg.answer_timeout_s:.0f} s; the car keeps its parameters", "error")
                fut.cancel()
                self._pending = None  # a hung backend keeps its thread; the session goes on without it
                self._pool = ThreadPoolExecutor(1, thread_name_prefix="rxr-chat-model")
            return
        self._pending = None
        try:
            res = fut.result()
        except (RxrError, Exception) as e:  # a backend that dies must not end the drive
            self.message(f"the model failed ({type(e).__name__}: {str(e)[:200]}); the car keeps its parameters", "error")
            return
        if kind == "mpc":
            self.last_answer = res
            self.emit("answer", instruction=text, completion=res.completion, params=res.params, changes=res.changes,
                      error=res.error, latency_s=round(res.latency_s, 3), tokens=res.tokens,
                      tok_s=round(res.tok_s, 1) if res.tok_s else None)
            if res.params is None:
                self.message(f"no usable parameters ({res.error}); the car keeps its parameters", "warning")
            elif self.twin is not None:
                self._verify(text, res)
            else:
                self.apply(res.params, f"answer to '{text[:60]}'")
        elif kind == "verify":
            self._take_verdict(text, p.answer, res)
        else:
            self.emit("decision", instruction=text, **res)
            if res["answer"] is False:
                self._ask("mpc", text, feedback=f"The car did not follow this yet: {res['explanation']}")

    def _take_verdict(self, text: str, answer: Answer | None, v: Verdict) -> None:
        assert answer is not None and answer.params is not None
        self.last_verdict = v
        d = v.to_dict()
        d["problem"] = d.pop("kind")  # ok | contact | solver | forward | backward | stall ("kind" names the event)
        self.emit("verdict", instruction=text, params=answer.params, **d)
        if v.ok:
            self.apply(answer.params, f"answer to '{text[:60]}' (twin: {v.reason}; checked in {v.check_s:.2f} s)")
            return
        self.message(f"rejected the answer: {v.reason}; the car keeps its parameters", "warning")
        if self._retries_left > 0 and text == self.instruction:
            self._retries_left -= 1
            self._ask("mpc", text, feedback=rejection_feedback(answer.params, v.reason))

    @property
    def thinking(self) -> bool:
        """A model is answering now (an instruction or a decision check)."""
        return self._pending is not None

    def settle_answers(self, realtime: float = 0.0, on_step=None) -> None:
        """Scripts: drive on until the answers pending now are in, and the instruction's MPC answer.

        The car cannot outrun the model: while it thinks, simulated time passes at ``realtime`` x real
        time, and at real time when the session runs as fast as it can (``realtime`` 0). Decision checks
        that fall due meanwhile are asked but not waited for: a judge slower than ``decision_every_s``
        would otherwise start a new check at each answer, and the script would never go on.
        """
        pace = realtime if realtime > 0 else 1.0
        period = 1.0 / self.sim.cfg.control_hz / pace
        first = self._pending
        while self._pending is not None and (self._pending is first or self._pending.kind in ("mpc", "verify")):
            t = time.perf_counter()
            self.step()
            if on_step:
                on_step()
            if self._pending is not None and not self._pending.future.done():
                time.sleep(max(0.0, period - (time.perf_counter() - t)))

    # ----- commands -------------------------------------------------------
    def perturb(self) -> None:
        """Apply the paper's oscillating start (qalpha 0, track_safety_margin 1) over the defaults."""
        self.apply(PERTURB, "perturb: the paper's oscillating start")

    def plot(self, path: str | Path) -> Path:
        """Plot the path driven so far (10 Hz x, y) on the track to ``path``; returns the image's path."""
        from robotxr1_cli.eval.plots import plot_xy

        xy = np.array(self.history) if self.history else np.zeros((0, 2))
        return plot_xy(self.track, xy, path, title=f"deploy-chat on {self.track.name}: {self.t:.0f} s")

    def save(self, path: str | Path) -> Path:
        """Write the track, simulated time, current parameters and all events to ``path`` as JSON."""
        write_json(path, {"track": self.track.name, "t": self.t, "params": self.params, "events": self.events})
        return Path(path)

    def summary(self) -> dict:
        """Simulated time, state count, and the mean s-speed and speed RMSE (m/s) over the last 5 s of states.

        The RMSE is against the requested speed, and None when the instruction asked for none.
        """
        sv = [s["s_speed"] for s in self.states[-50:]]
        return {"t": self.t, "states": len(self.states), "mean_s_speed_5s": float(np.mean(sv)) if sv else None,
                "speed_rmse_5s": rmse(np.array(sv) - self.requested_speed) if sv and self.requested_speed else None}

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._pool.shutdown(wait=False, cancel_futures=True)
        if self._log:
            self._log.close()
