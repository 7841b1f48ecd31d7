"""Many rollouts at once: worker processes that each hold their tracks' simulators and MPCs.

``RolloutPool`` keeps its workers across batches (the oracle's optimiser and the trainers' rewards call
``map`` once per batch); ``rollout_many`` is a one-off pool. A worker never outlives the process that
owns it, and ``map_safe`` turns an infrastructure failure (a dead worker, a timeout) into None for the
jobs it took, never a made-up score. What one rollout is: ``env.rollout``.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures import TimeoutError as FuturesTimeout
from concurrent.futures.process import BrokenProcessPool
from typing import Sequence

from robotxr1_cli.env.rollout import Job, Rollers, RolloutConfig, RolloutResult, as_jobs

_ROLLER: Rollers | None = None  # a worker process's rollers, built once by _init_worker


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def exit_with_parent(main_pid: int) -> None:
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


def rxr_env() -> dict[str, str]:
    """The owner's RXR_* settings (home, track path) as they are now, for its workers (``adopt_env``).

    A forkserver holds the environment of the moment it started, so its children would see stale settings.
    """
    return {k: v for k, v in os.environ.items() if k.startswith("RXR_")}


def adopt_env(env: dict[str, str]) -> None:
    """In a worker: take the owner's RXR_* settings (``rxr_env``) in place of the ones it inherited."""
    for k in [k for k in os.environ if k.startswith("RXR_") and k not in env]:
        del os.environ[k]
    os.environ.update(env)


def _init_worker(cfg: RolloutConfig, main_pid: int, env: dict[str, str]):
    global _ROLLER
    exit_with_parent(main_pid)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    adopt_env(env)
    _ROLLER = Rollers(cfg)


def _run_job(job: Job, keep_trace: bool) -> RolloutResult:
    assert _ROLLER is not None, "a pool worker runs jobs only after _init_worker"
    return _ROLLER.run(job, keep_trace)


def default_workers() -> int:
    """The default number of rollout workers: one per CPU core, at least one.

    Under a launcher with several processes on this machine (``accelerate launch``, ``torchrun``: they set
    ``LOCAL_WORLD_SIZE``) each process gets its share of the cores, so N trainer ranks never start more
    rollout workers together than the machine has cores.
    """
    try:
        local = max(1, int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    except ValueError:
        local = 1
    return max(1, (os.cpu_count() or 1) // local)


def process_context():
    """fork is fastest, but forking a process whose torch thread pools run can hang: then forkserver."""
    if os.name == "nt":
        return mp.get_context("spawn")
    return mp.get_context("forkserver" if "torch" in sys.modules else "fork")


def rollout_many(cfg: RolloutConfig, jobs: Sequence[Job | tuple], workers: int | None = None,
                 keep_trace: bool = False, progress=None) -> list[RolloutResult]:
    """Run jobs (``Job`` or ``(params, v_request[, track])``) in a one-off pool; results keep the order of ``jobs``.

    ``progress(done, total)`` is called after each finished job.
    """
    with RolloutPool(cfg, min(workers or default_workers(), max(1, len(jobs)))) as pool:
        return pool.map(jobs, keep_trace, progress)


class RolloutPool:
    """Rollout workers kept alive across batches (optimisers and trainers call ``map`` once per batch).

    With one worker the rollouts run in this process. A job is a ``Job``
    (or a plain ``(params, v_request[, track])`` tuple); a job without a
    track drives the pool's own (each worker builds a track's simulator and
    MPC once, on first use). Workers exit when this process dies. ``map`` raises when a worker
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
            self._ex = ProcessPoolExecutor(self.workers, mp_context=process_context(), initializer=_init_worker,
                                           initargs=(self.cfg, os.getpid(), rxr_env()))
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
        # the standard library names a pool's processes only in this attribute; read in this one place
        return list(self._ex._processes or {}) if self._ex is not None else []

    def map(self, jobs: Sequence[Job | tuple], keep_trace: bool = False, progress=None,
            timeout: float | None = None) -> list[RolloutResult]:
        """Run ``jobs`` on the workers; results keep the order of ``jobs``.

        ``progress(done, total)`` is called after each finished job. A failing worker raises, and so does ``timeout``
        (wall seconds for the whole batch) running out.
        """
        full = as_jobs(jobs)
        if self._ex is None:
            assert self._roller is not None, "map() runs inside 'with RolloutPool(...)', before close()"
            out = []
            for i, j in enumerate(full):
                out.append(self._roller.run(j, keep_trace))
                if progress:
                    progress(i + 1, len(full))
            return out
        results: list[RolloutResult | None] = [None] * len(full)
        futs = {self._ex.submit(_run_job, j, keep_trace): i for i, j in enumerate(full)}
        for done, f in enumerate(as_completed(futs, timeout=timeout), 1):
            results[futs[f]] = f.result()
            if progress:
                progress(done, len(full))
        return results  # type: ignore[return-value]

    def map_safe(self, jobs: Sequence[Job | tuple], keep_trace: bool = False,
                 timeout: float | None = None) -> list[RolloutResult | None]:
        """Like ``map``, but an infrastructure failure gives None for the jobs it took instead of raising."""
        if self._ex is None:
            return list(self.map(jobs, keep_trace))
        full = as_jobs(jobs)
        results: list[RolloutResult | None] = [None] * len(full)
        futs = {self._ex.submit(_run_job, j, keep_trace): i for i, j in enumerate(full)}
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
