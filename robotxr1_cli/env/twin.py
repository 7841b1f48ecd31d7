"""A digital twin that checks an answer's parameters before they reach the car.

The twin is a second simulator and MPC of the same track and vehicle. A check copies the car's state
(``Simulator.snapshot``) and the running MPC's state (its plan and multipliers, ``MPC.snapshot``), switches
the copy to the answer's parameters, and drives ahead, as fast as the machine allows, to the end of the
next full lap (the rest of the current lap, then ``TwinConfig.laps`` whole laps), at most ``max_s``
simulated seconds. It rejects the answer when

- the copy touches a wall (where, at what speed, which wall, how many seconds ahead),
- the MPC cannot solve with the parameters (it fell back to a stop command) or the simulation blows up,
- the instruction asks to reverse and the copy drives forward instead,
- the instruction asks to drive forward (follow the centerline, hold a speed, drive smoothly) and the copy
  drives backwards, or barely moves: its mean speed over the check stays below ``TwinConfig.min_speed`` (or
  half the speed asked for, where that is lower).

What the instruction asks for is its ``Intent``: from an evaluation set's behaviour label
(``intent_of``), or guessed from the words (``intent_of_instruction``), where an instruction to stop, or one
whose words say nothing the twin can check, asks nothing beyond safety.

The twin is the same model as the simulator the car drives in; on a real car it would be only as good as
the simulator is to that car (``docs/environment.md`` gives the fidelity).
"""

from __future__ import annotations

import re
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from typing import NamedTuple, Sequence

import numpy as np

from robotxr1_cli.env.behaviours import guess_behaviour
from robotxr1_cli.env.closed_loop import AHEAD, ALL, BRAKE, STEP_FALSE, TIME, ClosedLoop
from robotxr1_cli.env.mpc import MPC
from robotxr1_cli.env.pool import adopt_env, default_workers, process_context, rxr_env
from robotxr1_cli.env.rollout import Roller, RolloutConfig, make_mpc
from robotxr1_cli.env.sim.simulator import SimConfig, Simulator
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.params import DEFAULTS, param_key


@dataclass
class TwinConfig:
    """How far a check drives ahead (whole laps after the current one, capped in simulated s) and the reverse rule."""

    laps: float = 1.0
    max_s: float = 30.0
    brake: float = 3.0  # [m/s^2] the speed loop's braking: asked to reverse, the car gets v0 / brake + 1 s to stop
    reverse_forward_m: float = 2.0  # [m] after that, this much further forward rejects the answer (so does ending ahead)
    # [m/s] asked to drive forward, a mean speed over the check below this (or below half the speed asked for,
    # where that is lower) rejects the answer as standing still; 0 turns the rule off. Chosen on validation
    # answers among 0, 0.25, 0.5 and 1.0 (docs/results/smollm2-twin-progress/report.md).
    min_speed: float = 0.25


GOALS = ("any", "forward", "reverse")
_STOP = re.compile(r"\b(stop|halt|park|freeze|stand still|standstill|don'?t move|do not move|stay still|stay put)\b")


class Intent(NamedTuple):
    """What an instruction asks of the car's motion beyond safety: ``goal`` any | forward | reverse, and the
    speed it asks for (m/s), if any."""

    goal: str = "any"
    v_request: float | None = None


def intent_of(behaviour: str | None, v_request: float | None = None) -> Intent:
    """An evaluation prompt's intent from its behaviour label: reverse, or forward for the lap behaviours."""
    if behaviour == "reverse":
        return Intent("reverse")
    if behaviour == "speed" and v_request is not None and v_request <= 0:
        return Intent("reverse") if v_request < 0 else Intent()  # "drive at -1 m/s" reverses; 0 m/s stops
    if behaviour in ("centerline", "speed", "smooth"):
        return Intent("forward", v_request if behaviour == "speed" else None)
    return Intent()


def intent_of_instruction(text: str) -> Intent:
    """An instruction's intent from its words (deploy-chat, serve): an instruction to stop asks nothing beyond
    safety, and so does one whose behaviour cannot be told. Only the first line counts: a retry's note from the
    twin (``with_feedback``) follows on the next."""
    text = text.split("\n", 1)[0].replace("\u2019", "'")
    if _STOP.search(text.lower()):
        return Intent()
    try:
        behaviour, speed = guess_behaviour(text)
    except BadConfig:
        return Intent()
    return intent_of(behaviour, speed)


def as_intent(intent: Intent | bool | None) -> Intent:
    """An ``Intent`` from an Intent, None (nothing asked) or a bool (True: asked to reverse)."""
    if isinstance(intent, Intent):
        if intent.goal not in GOALS:
            raise BadConfig(f"unknown goal '{intent.goal}'; use {', '.join(GOALS)}")
        return intent
    return Intent("reverse") if intent else Intent()


@dataclass(frozen=True)
class Verdict:
    """A check's outcome, with the reason in a driver's words and where the problem showed.

    ``kind``: ok | contact | solver | forward (asked to reverse, drove forward) | backward (asked to drive
    forward, drove backwards) | stall (asked to drive forward, barely moved). ``ahead_s`` is how many
    simulated seconds after the answer the problem showed, ``check_s`` the wall time the check took.
    """

    ok: bool
    kind: str
    reason: str
    ahead_s: float | None = None
    s: float | None = None
    speed: float | None = None
    wall: str | None = None
    driven_s: float = 0.0
    driven_m: float = 0.0
    check_s: float = 0.0

    def to_dict(self) -> dict:
        return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in asdict(self).items()}


class DigitalTwin:
    """One track's twin: built once (its QP and plant compile once), checked many times."""

    def __init__(self, track, cfg: TwinConfig | None = None, vehicle: str = "nuc2"):
        self.track = track
        self.cfg = cfg or TwinConfig()
        self.sim = Simulator(track, SimConfig(vehicle=vehicle, contact="stop"))
        self.mpc: MPC = make_mpc(track, self.sim.vp)

    def check_from(self, sim: Simulator, mpc: MPC, params: dict, intent: Intent | bool | None = None) -> Verdict:
        """Check ``params`` from a live simulator and MPC (their state is copied, never changed)."""
        return self.check(sim.snapshot(), mpc.snapshot(), params, intent)

    def check(self, car: dict, controller: dict, params: dict, intent: Intent | bool | None = None) -> Verdict:
        """Drive ``params`` ahead from the snapshots ``car`` (Simulator) and ``controller`` (MPC).

        ``intent``: what the instruction asks for (an ``Intent``; True: to reverse; None or False: safety only).
        """
        t0 = time.perf_counter()
        sim, mpc, tr, cfg = self.sim, self.mpc, self.track, self.cfg
        it = as_intent(intent)
        reverse, forward = it.goal == "reverse", it.goal == "forward"
        sim.restore(car)
        sim.collided = False
        mpc.restore(controller)
        mpc.set_params(dict(DEFAULTS) | dict(params))
        start_t, start_p = sim.time, sim.progress
        s0 = float(tr.wrap(sim.s))
        # to the lap line (behind the car when it reverses), then whole laps
        ahead_m = ((s0 if reverse else tr.length - s0) or tr.length) + cfg.laps * tr.length
        steps = int(round(cfg.max_s * sim.cfg.control_hz))
        grace = float(np.hypot(sim.x[3], sim.x[4])) / cfg.brake + 1.0
        at_grace: float | None = None  # progress when the grace ran out
        verdict: tuple[str, str | None] | None = None
        loop = ClosedLoop.of(sim, mpc)
        if loop is not None:  # the same periods in C, stopping where the loop below stops
            verdict, speed = self._drive_c(loop, steps, it, start_t, start_p, grace, ahead_m)
            steps = 0
        for _ in range(steps):
            speed = float(np.hypot(sim.x[3], sim.x[4]))
            cmd = mpc.solve(sim.frenet_state())
            if mpc.stats.fallbacks_brake:
                verdict = ("solver", f"the controller cannot solve with these parameters "
                                     f"({mpc.stats.failures} failed solves in a row); it would brake to a stop")
                break
            if not sim.step(cmd.speed, cmd.steer, cmd.accel, record=False):
                if not np.all(np.isfinite(sim.x[:3])):
                    verdict = ("solver", "the simulation of these parameters becomes unstable")
                else:
                    verdict = ("contact", None)
                break
            driven = sim.progress - start_p
            if (reverse or forward) and at_grace is None and sim.time - start_t >= grace:
                at_grace = max(driven, 0.0) if reverse else min(driven, 0.0)
            if reverse and at_grace is not None and driven > at_grace + cfg.reverse_forward_m:
                verdict = ("forward", f"you asked to reverse, but with these parameters the car keeps driving "
                                      f"forward ({driven:.1f} m in {sim.time - start_t:.1f} s)")
                break
            if forward and at_grace is not None and driven < at_grace - cfg.reverse_forward_m:
                verdict = ("backward", f"you asked to drive forward, but with these parameters the car drives "
                                       f"backwards ({-driven:.1f} m in {sim.time - start_t:.1f} s)")
                break
            if abs(driven) >= ahead_m:
                break
        ahead = sim.time - start_t
        driven_m, check_s = sim.progress - start_p, time.perf_counter() - t0
        if verdict is None and reverse and driven_m > 0:
            verdict = ("forward", f"you asked to reverse, but with these parameters the car ends {driven_m:.1f} m "
                                  f"ahead of where it started after {ahead:.1f} s")
        need = pace_needed(it, cfg)
        if verdict is None and need > 0 and ahead > 0 and driven_m / ahead < need:
            verdict = ("stall", f"you asked to drive on, but with these parameters the car barely moves "
                                f"({driven_m:.1f} m in {ahead:.1f} s, {driven_m / ahead:.2f} m/s; at least "
                                f"{need:.2f} m/s is needed)")
        if verdict is None:
            return Verdict(True, "ok", f"safe for {ahead:.1f} s ahead ({abs(driven_m):.0f} m)",
                           driven_s=ahead, driven_m=driven_m, check_s=check_s)
        kind, reason = verdict
        s = float(tr.wrap(sim.s))
        wall = None
        if kind == "contact":
            wall = "left wall" if sim.n > 0 else "right wall"
            reason = f"the car would hit the {wall} {ahead:.1f} s ahead, at s = {s:.1f} m and {speed:.1f} m/s"
        return Verdict(False, kind, reason or kind, ahead, s, speed, wall, driven_s=ahead, driven_m=driven_m,
                       check_s=check_s)


    def _drive_c(self, loop: ClosedLoop, steps: int, it: Intent, start_t: float, start_p: float, grace: float,
                 ahead_m: float) -> tuple[tuple[str, str | None] | None, float]:
        """``check``'s drive in C: (verdict or None, the speed before the last period), every rule as in its loop."""
        sim, mpc, cfg = self.sim, self.mpc, self.cfg
        reverse, forward = it.goal == "reverse", it.goal == "forward"
        at_grace: float | None = None
        speed = 0.0
        while steps > 0:
            kw: dict = {"stop_on_brake": True, "t0": start_t, "p0": start_p, "ahead": ahead_m}
            if (reverse or forward) and at_grace is None:
                kw["post_t"] = grace
            elif reverse and at_grace is not None:
                kw["hi"] = at_grace + cfg.reverse_forward_m
            elif forward and at_grace is not None:
                kw["lo"] = at_grace - cfg.reverse_forward_m
            why = loop.drive(steps, steps, **kw)
            steps -= loop.steps_done
            speed = loop.speed_before
            if why == BRAKE:
                return ("solver", f"the controller cannot solve with these parameters "
                                  f"({mpc.stats.failures} failed solves in a row); it would brake to a stop"), speed
            if why == STEP_FALSE:
                if not np.all(np.isfinite(sim.x[:3])):
                    return ("solver", "the simulation of these parameters becomes unstable"), speed
                return ("contact", None), speed
            driven = sim.progress - start_p
            if why == TIME:
                at_grace = max(driven, 0.0) if reverse else min(driven, 0.0)
            if reverse and at_grace is not None and driven > at_grace + cfg.reverse_forward_m:
                return ("forward", f"you asked to reverse, but with these parameters the car keeps driving "
                                   f"forward ({driven:.1f} m in {sim.time - start_t:.1f} s)"), speed
            if forward and at_grace is not None and driven < at_grace - cfg.reverse_forward_m:
                return ("backward", f"you asked to drive forward, but with these parameters the car drives "
                                    f"backwards ({-driven:.1f} m in {sim.time - start_t:.1f} s)"), speed
            if why in (AHEAD, ALL) or abs(driven) >= ahead_m:
                break
        return None, speed

def rejection_feedback(params: dict, reason: str) -> str:
    """What a model is told when the twin rejected its answer (deploy-chat --retry, eval-control --retry)."""
    shown = ", ".join(f"'{k}': {x:g}" for k, x in params.items())
    return f"A simulation check rejected your last answer {{{shown}}}: {reason}. Give parameters that avoid this."


def with_feedback(instruction: str, feedback: str) -> str:
    """The instruction asked again with a note: the instruction's line, then the note in brackets."""
    return f"{instruction}\n({feedback})"


def pace_needed(intent: Intent, cfg: TwinConfig) -> float:
    """The mean speed (m/s) a check must reach for a forward intent: ``min_speed``, or half the speed asked
    for where that is lower (so an instruction to creep is not rejected for creeping); 0 for other intents."""
    if intent.goal != "forward":
        return 0.0
    if intent.v_request is not None and intent.v_request > 0:
        return min(cfg.min_speed, 0.5 * intent.v_request)
    return cfg.min_speed


def _canonical(intent: Intent, cfg: TwinConfig) -> Intent:
    """The intent as far as a check can tell it apart: a requested speed that sets no lower bar than
    ``min_speed`` is dropped, so one check serves every such prompt with the same parameters."""
    if intent.goal == "forward" and intent.v_request is not None and pace_needed(intent, cfg) >= cfg.min_speed:
        return Intent("forward")
    return intent


_WORKER: dict = {}


def twin_at_start(rcfg: RolloutConfig, cfg: TwinConfig | None = None) -> tuple[Roller, DigitalTwin]:
    """A car standing at the protocol's start (``Roller.start``) and a twin of its track, to check answers from there."""
    roller = Roller(rcfg)
    roller.start()
    return roller, DigitalTwin(roller.track, cfg, vehicle=rcfg.vehicle)


def _init_worker(rcfg: RolloutConfig, env: dict[str, str] | None = None, cfg: TwinConfig | None = None) -> None:
    if env is not None:
        adopt_env(env)
    _WORKER["roller"], _WORKER["twin"] = twin_at_start(rcfg, cfg)


def _check_job(job: tuple[dict, Intent]) -> Verdict:
    roller = _WORKER["roller"]
    return _WORKER["twin"].check_from(roller.sim, roller.mpc, job[0], job[1])


def check_from_start(rcfg: RolloutConfig, jobs: Sequence[tuple[dict | None, Intent | bool]],
                     workers: int | None = None, cache: dict | None = None,
                     cfg: TwinConfig | None = None) -> list[Verdict | None]:
    """Verdicts on ``(params, intent)`` jobs, each checked from the protocol's start (``Roller.start``), in order.

    A job without parameters gets None; equal jobs are checked once and share one Verdict. What eval-control
    --verify and --answers --verify use: a worker process per core, each with its own twin. ``cache`` keeps
    verdicts across calls (the check is deterministic): a job found there is not checked again. ``cfg``: the
    twin's settings (default ``TwinConfig()``).
    """
    cache = {} if cache is None else cache
    scope = repr(rcfg) + repr(cfg or TwinConfig())
    tcfg = cfg or TwinConfig()
    asked = [(p, _canonical(as_intent(i), tcfg)) for p, i in jobs]
    distinct: dict[tuple[str, Intent], tuple[dict, Intent]] = {}
    for params, intent in asked:
        if params is not None and (scope, param_key(params), intent) not in cache:
            distinct.setdefault((param_key(params), intent), (params, intent))
    todo = list(distinct.values())
    workers = min(workers or default_workers(), max(1, len(todo)))
    if not todo:
        verdicts: list[Verdict] = []
    elif workers == 1:
        _init_worker(rcfg, None, cfg)
        verdicts = [_check_job(j) for j in todo]
    else:
        with ProcessPoolExecutor(workers, mp_context=process_context(), initializer=_init_worker,
                                 initargs=(rcfg, rxr_env(), cfg)) as ex:
            verdicts = list(ex.map(_check_job, todo))
    for (k, r), v in zip(distinct, verdicts):
        cache[(scope, k, r)] = v
    return [None if p is None else cache[(scope, param_key(p), r)] for p, r in asked]
