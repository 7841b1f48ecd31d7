"""One rollout under the paper's protocol, and a process pool for many.

Protocol (upstream reward code): the car starts on the raceline at the
default parameters' speed, the proposed parameters are applied, it settles
for 5 s, then 1000 samples at 50 Hz (20 s) are recorded. A wall collision
at any time gives every metric the penalty 69.
"""

from __future__ import annotations

import ctypes
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures import TimeoutError as FuturesTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from robotxr1_cli.env.metrics import CRASH_PENALTY, metrics
from robotxr1_cli.env.mpc import MPC, MPCConfig, MPCStats
from robotxr1_cli.env.sim.simulator import SAMPLE_HZ, SimConfig, Simulator
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.params import DEFAULTS


@dataclass
class RolloutConfig:
    track: str = "grand_tour"
    settle_s: float = 5.0
    record_samples: int = 1000
    start_s: float | None = None  # None: the start of the track's straightest 3 m
    vehicle: str = "nuc2"
    seed: int = 0
    keep_trace: bool = False


@dataclass
class RolloutResult:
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


# ----- worker pool -------------------------------------------------------
_ROLLER: Rollers | None = None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def _exit_with_parent(main_pid: int) -> None:
    """A worker must never outlive the process that owns its pool (kill -9, an out-of-memory kill).

    The direct parent is the owner (fork) or the forkserver it started; the kernel kills the worker when
    that parent dies (Linux), and a watchdog thread also exits once it is re-parented or the owner is gone.
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    parent = os.getppid()

    def orphaned() -> bool:
        return os.getppid() != parent or not _alive(main_pid)

    if orphaned():  # the owner died before prctl took effect
        os._exit(0)

    def watch():
        while True:
            time.sleep(1.0)
            if orphaned():
                os._exit(0)

    threading.Thread(target=watch, daemon=True, name="rxr-parent-watch").start()


class Rollers:
    """One Roller per track, the pool's own track built at once and any other on first use."""

    def __init__(self, cfg: RolloutConfig):
        self.cfg = cfg
        self.by_track = {cfg.track: Roller(cfg)}

    def get(self, track: str | None) -> Roller:
        track = track or self.cfg.track
        if track not in self.by_track:
            self.by_track[track] = Roller(replace(self.cfg, track=track))
        return self.by_track[track]

    def run(self, params, v_request, keep, track=None) -> RolloutResult:
        return self.get(track).run(params, v_request, keep)


def _init_worker(cfg: RolloutConfig, main_pid: int):
    global _ROLLER
    _exit_with_parent(main_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _ROLLER = Rollers(cfg)


def _run_job(job):
    assert _ROLLER is not None, "a pool worker runs jobs only after _init_worker"
    return _ROLLER.run(*job)


def _full_jobs(jobs, keep_trace: bool) -> list[tuple]:
    """``(params, v_request[, track])`` jobs as the workers take them: ``(params, v_request, keep, track)``."""
    return [(j[0], j[1], keep_trace, j[2] if len(j) > 2 else None) for j in jobs]


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def _context():
    """fork is fastest, but forking a process whose torch thread pools run can hang: then forkserver."""
    if os.name == "nt":
        return mp.get_context("spawn")
    return mp.get_context("forkserver" if "torch" in sys.modules else "fork")


def rollout_many(cfg: RolloutConfig, jobs: list[tuple], workers: int | None = None,
                 keep_trace: bool = False, progress=None) -> list[RolloutResult]:
    """Run ``(params, v_request[, track])`` jobs in a one-off pool; results keep the order of ``jobs``.

    ``progress(done, total)`` is called after each finished job.
    """
    with RolloutPool(cfg, min(workers or default_workers(), max(1, len(jobs)))) as pool:
        return pool.map(jobs, keep_trace, progress)


class RolloutPool:
    """Rollout workers kept alive across batches (optimisers and trainers call ``map`` once per batch).

    With one worker the rollouts run in this process. A job is ``(params,
    v_request)`` on the pool's track, or ``(params, v_request, track)`` on
    another (each worker builds a track's simulator and MPC once, on first
    use). Workers exit when this process dies. ``map`` raises when a worker
    fails; ``map_safe`` returns None for the jobs an infrastructure failure
    (a dead worker, a timeout) took, starts fresh workers, and counts the
    failures.
    """

    def __init__(self, cfg: RolloutConfig, workers: int | None = None):
        self.cfg = cfg
        self.workers = workers or default_workers()
        self.infra_failures = 0
        self._ex: ProcessPoolExecutor | None = None
        self._roller: Rollers | None = None  # rollouts in this process when there is one worker

    def _start(self):
        if self.workers > 1:
            self._ex = ProcessPoolExecutor(self.workers, mp_context=_context(), initializer=_init_worker,
                                           initargs=(self.cfg, os.getpid()))
        else:
            self._roller = Rollers(self.cfg)

    def __enter__(self):
        self._start()
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self._ex is not None:
            self._ex.shutdown(cancel_futures=True)
        self._ex = None

    def pids(self) -> list[int]:
        """The worker processes' ids (empty when rollouts run in this process)."""
        return list(self._ex._processes) if self._ex is not None else []

    def map(self, jobs: list[tuple], keep_trace: bool = False, progress=None,
            timeout: float | None = None) -> list[RolloutResult]:
        full = _full_jobs(jobs, keep_trace)
        if self._ex is None:
            assert self._roller is not None, "map() runs inside 'with RolloutPool(...)', before close()"
            out = []
            for i, j in enumerate(full):
                out.append(self._roller.run(*j))
                if progress:
                    progress(i + 1, len(full))
            return out
        results: list[RolloutResult | None] = [None] * len(full)
        futs = {self._ex.submit(_run_job, j): i for i, j in enumerate(full)}
        for done, f in enumerate(as_completed(futs, timeout=timeout), 1):
            results[futs[f]] = f.result()
            if progress:
                progress(done, len(full))
        return results  # type: ignore[return-value]

    def map_safe(self, jobs: list[tuple], keep_trace: bool = False,
                 timeout: float | None = None) -> list[RolloutResult | None]:
        """Like ``map``, but an infrastructure failure gives None for the jobs it took instead of raising."""
        if self._ex is None:
            return list(self.map(jobs, keep_trace))
        full = _full_jobs(jobs, keep_trace)
        results: list[RolloutResult | None] = [None] * len(full)
        futs = {self._ex.submit(_run_job, j): i for i, j in enumerate(full)}
        broken = False
        try:
            for f in as_completed(futs, timeout=timeout):
                try:
                    results[futs[f]] = f.result()
                except BrokenProcessPool:
                    broken = True
        except FuturesTimeout:
            broken = True
        if broken:
            self.infra_failures += sum(r is None for r in results)
            for pid in self.pids():  # a hung or half-dead pool is replaced whole
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass
            self._ex.shutdown(wait=False, cancel_futures=True)
            self._start()
        return results
