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

from robotxr1_cli.env.metrics import CRASH_PENALTY, metrics
from robotxr1_cli.env.mpc import MPC, MPCConfig, MPCStats
from robotxr1_cli.env.sim.simulator import SAMPLE_HZ, SimConfig, Simulator
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.params import DEFAULTS


@dataclass
class RolloutConfig:
    """The rollout protocol: track, settling time (s), samples recorded at 50 Hz, start s (m), vehicle and seed."""

    track: str = "grand_tour"
    settle_s: float = 5.0
    record_samples: int = 1000
    start_s: float | None = None  # None: the start of the track's straightest 3 m
    vehicle: str = "nuc2"
    seed: int = 0
    keep_trace: bool = False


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

    Returns the simulated time of a wall collision, or None when the car stayed on the track.
    """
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
        self.sim = Simulator(self.track, SimConfig(vehicle=cfg.vehicle, seed=cfg.seed))
        self.start_s = self.track.straight_start() if cfg.start_s is None else cfg.start_s
        self.mpc = make_mpc(self.track, self.sim.vp, mpc_cfg)

    def run(self, params: dict | None = None, v_request: float | None = None, keep_trace: bool | None = None) -> RolloutResult:
        """Drive one rollout under the protocol with ``params`` over the defaults, scored against ``v_request`` (m/s).

        A crash or an empty trace scores every error metric the penalty; so does any metric value that is not finite.
        """
        t0 = time.perf_counter()
        cfg, sim, mpc = self.cfg, self.sim, self.mpc
        s0 = self.start_s
        v0 = float(np.clip(self.track.vref_at(s0), DEFAULTS["v_min"], DEFAULTS["v_max"]))
        sim.reset(s=s0, v=v0)
        mpc.reset()
        mpc.stats = MPCStats()
        p = start_mpc(mpc, sim.frenet_state(), params)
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
            time.perf_counter() - t0, trace if keep else None,
        )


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
