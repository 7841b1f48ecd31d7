"""One rollout under the training protocol: what a job is, how one is driven, and the objects that drive it.

Protocol (upstream reward code): the car starts on the raceline at the
default parameters' speed, the proposed parameters are applied, it settles
for 5 s, then 1000 samples at 50 Hz (20 s) are recorded. A wall collision
at any time gives every metric the penalty 69. Many rollouts at once, in
worker processes: ``env.pool``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import NamedTuple, Sequence

import numpy as np

from robotxr1_cli.env.closed_loop import STEP_FALSE, ClosedLoop
from robotxr1_cli.env.metrics import CRASH_PENALTY, NOTHING_RECORDED, metrics
from robotxr1_cli.env.mpc import MPC, MPCConfig, MPCStats
from robotxr1_cli.env.sim.simulator import COL, SAMPLE_HZ, SimConfig, Simulator
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.params import DEFAULTS


@dataclass
class RolloutConfig:
    """The rollout protocol, the track, the vehicle and the seed.

    ``train`` (upstream's training reward, what grpo-mpc scores): start on the raceline at the default
    speed at the straightest stretch, settle ``settle_s``, record ``record_samples`` at 50 Hz; a wall
    contact ends the drive and scores every metric 69. ``paper`` (upstream's mpc_tester, the paper's
    Table 2): start at the raceline's first point from standstill; a contact halts the car as the F1TENTH
    simulator does and the drive goes on; the lap behaviours are scored over the second lap (the samples
    between the first and the second crossing of the lap line), reverse over the first ``reverse_s``
    seconds; ``lap_timeout_s`` ends it; nothing recorded scores 69.69.
    """

    track: str = "grand_tour"
    protocol: str = "train"  # "train" | "paper"
    settle_s: float = 5.0  # train
    record_samples: int = 1000  # train
    start_s: float | None = None  # train; None: the start of the track's straightest 3 m
    lap_timeout_s: float = 120.0  # paper: upstream's timeout of one test
    reverse_s: float = 50.0  # paper: upstream records 5000 odometry messages, published at 100 Hz
    vehicle: str = "nuc2"
    seed: int = 0
    keep_trace: bool = False

    def __post_init__(self):
        if self.protocol not in PROTOCOLS:
            raise BadConfig(f"unknown protocol '{self.protocol}'; use {' or '.join(PROTOCOLS)}")


PROTOCOLS = ("paper", "train")


class Job(NamedTuple):
    """One rollout to drive: parameters over the defaults, the requested speed (E_V's reference), the track."""

    params: dict | None
    v_request: float | None = None
    track: str | None = None  # None: the pool's own track


def as_jobs(jobs: Sequence[Job | tuple]) -> list[Job]:
    """Jobs from ``Job``s or plain ``(params, v_request[, track])`` tuples."""
    return [j if isinstance(j, Job) else Job(*j) for j in jobs]


@dataclass
class RolloutResult:
    """One rollout's outcome: full parameters, metrics, crash time (simulated s), solver counts and times, trace.

    ``solve_ms_median`` is the median MPC solve in milliseconds, ``wall_s`` the rollout's wall time in seconds.
    """

    params: dict
    metrics: dict
    crashed: bool
    crash_time: float | None
    solver_failures: int
    solves: int
    solve_ms_median: float
    wall_s: float
    trace: np.ndarray | None = field(default=None, repr=False)
    protocol: str = "train"
    contacts: int = 0  # paper: wall contacts (the car halted and drove on, or stood)
    contact_s: float = 0.0  # paper: simulated seconds standing at a wall
    laps: float = 0.0  # laps driven (progress / track length)
    # paper: sample ranges [start, end) of the trace each kind of behaviour is scored over
    windows: dict[str, tuple[int, int]] = field(default_factory=dict)
    lap_complete: bool = True  # paper: the scored lap ended at the second crossing, not at the timeout

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("trace")
        return d


def make_mpc(track, vp, mpc_cfg: MPCConfig | None = None) -> MPC:
    """The MPC for a vehicle: its wheelbase and steering limits (angle capped at 0.4 rad)."""
    return MPC(track, mpc_cfg or MPCConfig(wheelbase=vp.wheelbase, delta_max=min(0.4, vp.steer_max),
                                           ddelta_max=vp.steer_rate_max))


def start_mpc(mpc: MPC, state, params: dict | None) -> dict:
    """Warm-start on the default parameters, then switch to ``params`` (the rollout protocol); the full set."""
    p = dict(DEFAULTS)
    p.update(params or {})
    mpc.set_params(DEFAULTS)
    mpc.solve(state)
    mpc.set_params(p)
    return p


def drive(sim: Simulator, mpc: MPC, steps: int, record_from: int = 0) -> float | None:
    """Close the loop for ``steps`` controller periods, recording from step ``record_from``.

    Returns the simulated time of a wall collision, or None when the car stayed on the track. The periods run in
    C where the loop is compiled (``env/closed_loop.py``), else here.
    """
    loop = ClosedLoop.of(sim, mpc)
    if loop is not None:
        return sim.time if loop.drive(steps, record_from) == STEP_FALSE else None
    for k in range(steps):
        cmd = mpc.solve(sim.frenet_state())
        if not sim.step(cmd.speed, cmd.steer, cmd.accel, record=k >= record_from):
            return sim.time
    return None


class Roller:
    """Holds one track's simulator and MPC so repeated rollouts build nothing."""

    def __init__(self, cfg: RolloutConfig, track=None, mpc_cfg: MPCConfig | None = None):
        self.cfg = cfg
        self.track = track or load_track(cfg.track)
        contact = "halt" if cfg.protocol == "paper" else "stop"
        self.sim = Simulator(self.track, SimConfig(vehicle=cfg.vehicle, seed=cfg.seed, contact=contact))
        self.start_s = self.track.straight_start() if cfg.start_s is None else cfg.start_s
        self.mpc = make_mpc(self.track, self.sim.vp, mpc_cfg)

    def run(self, params: dict | None = None, v_request: float | None = None, keep_trace: bool | None = None) -> RolloutResult:
        """Drive one rollout under the protocol with ``params`` over the defaults, scored against ``v_request`` (m/s).

        A crash or an empty trace scores every error metric the penalty; so does any metric value that is not finite.
        """
        if self.cfg.protocol == "paper":
            return self._run_paper(params, v_request, keep_trace)
        t0 = time.perf_counter()
        cfg, sim, mpc = self.cfg, self.sim, self.mpc
        p = self.start(params)
        settle = int(round(cfg.settle_s * sim.cfg.control_hz))
        record_steps = int(math.ceil(cfg.record_samples / SAMPLE_HZ * sim.cfg.control_hz))
        crash_time = drive(sim, mpc, settle + record_steps, record_from=settle)
        trace = sim.trace()[: cfg.record_samples]
        crashed = crash_time is not None
        if crashed or len(trace) == 0:
            m = {k: CRASH_PENALTY for k in ("E_C", "E_V", "E_R", "E_S", "E_S_imu", "E_S_lat", "E_S_ax", "E_raceline")}
            m["mean_speed"] = 0.0
        else:
            m = metrics(trace, self.track, v_request)
            if not all(math.isfinite(v) for v in m.values()):
                m = {k: (v if math.isfinite(v) else CRASH_PENALTY) for k, v in m.items()}
        st = mpc.stats
        keep = cfg.keep_trace if keep_trace is None else keep_trace
        return RolloutResult(
            p, m, crashed, crash_time, st.failures, st.solves,
            float(np.median(st.solve_ms)) if st.solve_ms else 0.0,
            time.perf_counter() - t0, trace if keep else None, "train", int(crashed), 0.0, round(sim.laps, 3),
        )


    def start(self, params: dict | None = None) -> dict:
        """The car at the protocol's start, the MPC warm-started on the defaults, then ``params``; the full set.

        ``paper``: standstill at the raceline's first point (upstream's /initialpose). ``train``: on the raceline
        at ``start_s`` at the default parameters' speed there.
        """
        sim, mpc = self.sim, self.mpc
        if self.cfg.protocol == "paper":
            sim.reset(s=0.0, v=0.0)
        else:
            v0 = float(np.clip(self.track.vref_at(self.start_s), DEFAULTS["v_min"], DEFAULTS["v_max"]))
            sim.reset(s=self.start_s, v=v0)
        mpc.reset()
        mpc.stats = MPCStats()
        return start_mpc(mpc, sim.frenet_state(), params)

    def _run_paper(self, params: dict | None, v_request: float | None, keep_trace: bool | None) -> RolloutResult:
        """The paper's test: standstill at the raceline's first point, the second lap (and ``reverse_s`` s) recorded."""
        t0 = time.perf_counter()
        cfg, sim, mpc = self.cfg, self.sim, self.mpc
        p = self.start(params)
        two_laps = 2.0 * self.track.length
        max_steps = int(round(cfg.lap_timeout_s * sim.cfg.control_hz))
        loop = ClosedLoop.of(sim, mpc)
        if loop is not None:  # the same loop in C: it stops where this one breaks
            loop.drive(max_steps, pre_p=two_laps, pre_t=cfg.reverse_s)
            max_steps = 0
        for _ in range(max_steps):
            if sim.progress >= two_laps and sim.time >= cfg.reverse_s:
                break
            cmd = mpc.solve(sim.frenet_state())
            if not sim.step(cmd.speed, cmd.steer, cmd.accel):  # only a numerical blow-up ends a halting drive
                break
        trace = sim.trace()
        windows = paper_windows(trace, cfg.reverse_s)
        m = paper_metrics(trace, windows, self.track, v_request)
        st = mpc.stats
        keep = cfg.keep_trace if keep_trace is None else keep_trace
        return RolloutResult(
            p, m, sim.contacts > 0, None, st.failures, st.solves,
            float(np.median(st.solve_ms)) if st.solve_ms else 0.0, time.perf_counter() - t0,
            trace if keep else None, "paper", sim.contacts, round(sim.contact_s, 2), round(sim.laps, 3), windows,
            bool(len(trace)) and float(np.max(trace[:, COL["laps"]])) >= 2.0,
        )


def paper_windows(trace: np.ndarray, reverse_s: float) -> dict[str, tuple[int, int]]:
    """Where the paper's test reads its samples: ``lap`` between the first and second forward lap-line crossing
    (upstream's lap analyser counts only forward wraps), ``reverse`` the first ``reverse_s`` seconds.

    A car that crossed once but not twice is scored over what came after the crossing, standing included, as
    upstream's tester does when its timeout ends the lap (``RolloutResult.lap_complete`` is then False).
    """
    laps = np.maximum.accumulate(np.floor(trace[:, COL["laps"]])) if len(trace) else np.zeros(0)
    start = int(np.searchsorted(laps, 1.0)) if len(laps) else 0
    end = int(np.searchsorted(laps, 2.0)) if len(laps) else 0
    n_rev = int(np.searchsorted(trace[:, COL["t"]], reverse_s, side="right")) if len(trace) else 0
    return {"lap": (start, max(start, end)), "reverse": (0, n_rev)}


def paper_metrics(trace: np.ndarray, windows: dict[str, tuple[int, int]], track, v_request: float | None) -> dict:
    """Every metric over its window of a paper-protocol trace (69.69 where the window is empty)."""
    a, b = windows["lap"]
    lap = metrics(trace[a:b], track, v_request) if b > a else {}
    ra, rb = windows["reverse"]
    rev = metrics(trace[ra:rb], track) if rb > ra else {}
    keys = ("E_C", "E_S", "E_S_imu", "E_S_lat", "E_S_ax", "E_raceline") + (("E_V",) if v_request is not None else ())
    out = {k: lap.get(k, NOTHING_RECORDED) for k in keys}
    out["E_R"] = rev.get("E_R", NOTHING_RECORDED)
    out["mean_speed"] = lap.get("mean_speed", 0.0)
    return {k: (v if math.isfinite(v) else NOTHING_RECORDED) for k, v in out.items()}


class Rollers:
    """One Roller per track, the pool's own track built at once and any other on first use."""

    def __init__(self, cfg: RolloutConfig):
        self.cfg = cfg
        self.by_track = {cfg.track: Roller(cfg)}

    def get(self, track: str | None) -> Roller:
        """The Roller of ``track`` (None: the pool's own track), built on first use."""
        track = track or self.cfg.track
        if track not in self.by_track:
            self.by_track[track] = Roller(replace(self.cfg, track=track))
        return self.by_track[track]

    def run(self, job: Job, keep_trace: bool = False) -> RolloutResult:
        """Drive one job on its track's Roller."""
        return self.get(job.track).run(job.params, job.v_request, keep_trace)
