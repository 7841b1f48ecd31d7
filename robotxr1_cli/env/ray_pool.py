"""Rollouts on Ray actors: ``RolloutPool``'s semantics on a Ray cluster (``--rollouts ray[:ADDRESS]``).

Each actor holds its own ``Rollers`` (a track's simulator and MPC, built once on first use), so a cluster
of CPU nodes serves the rollouts of a trainer on a GPU node. As with the local pool, an infrastructure
failure (an actor that died, a batch that ran past its timeout) gives None for the jobs it took, never a
made-up score; the dead or hung actors are replaced before the next batch. An exception raised by the
rollout code itself is a bug and is raised. Ray is an optional extra: ``pip install 'robotxr1-cli[ray]'``.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Sequence

from robotxr1_cli.env.pool import default_workers
from robotxr1_cli.env.rollout import Job, Rollers, RolloutConfig, RolloutResult, as_jobs
from robotxr1_cli.errors import BadConfig


def require_ray(what: str = "--rollouts ray") -> None:
    """One clear line when Ray is not installed."""
    if importlib.util.find_spec("ray") is None:
        raise BadConfig(f"{what} needs Ray: pip install 'robotxr1-cli[ray]' (or use --rollouts local)")


def rollouts_spec(spec: str) -> tuple[str, str | None]:
    """``--rollouts`` read: ("local", None), ("ray", None: a local Ray or RAY_ADDRESS) or ("ray", ADDRESS)."""
    if spec == "local":
        return "local", None
    if spec == "ray" or spec.startswith("ray:"):
        return "ray", spec[len("ray:"):] or None
    raise BadConfig(f"unknown --rollouts '{spec}'; use local, ray or ray:ADDRESS (e.g. ray:auto, ray:10.0.0.1:6379)")


class _RollerActor:
    """The body of one Ray actor: its own rollers, built once per track."""

    def __init__(self, cfg: RolloutConfig):
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        self.rollers = Rollers(cfg)

    def run(self, job: Job, keep_trace: bool) -> RolloutResult:
        return self.rollers.run(job, keep_trace)

    def pid(self) -> int:
        return os.getpid()


class RayRolloutPool:
    """``workers`` Ray actors (one CPU each); ``map`` and ``map_safe`` as ``RolloutPool``'s, results in job order.

    ``address`` None starts (or joins) a Ray instance on this machine with ``workers`` CPUs; "auto" or
    "HOST:PORT" joins a running cluster. A pool that started Ray shuts it down on close.
    """

    def __init__(self, cfg: RolloutConfig, workers: int | None = None, address: str | None = None):
        require_ray()
        self.cfg = cfg
        self.workers = workers or default_workers()
        self.address = address
        self.infra_failures = 0
        self.replaced = 0  # actors started in place of dead or hung ones
        self._actors: list = []
        self._owns_ray = False

    def __enter__(self):
        import ray

        if not ray.is_initialized():
            kw: dict = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
            if self.address:
                ray.init(address=self.address, **kw)
            else:
                ray.init(num_cpus=self.workers, **kw)
            self._owns_ray = True
        self._actor_cls = ray.remote(num_cpus=1, max_restarts=0)(_RollerActor)
        self._actors = [self._new_actor() for _ in range(self.workers)]
        return self

    def __exit__(self, *exc):
        self.close()

    def _new_actor(self):
        return self._actor_cls.remote(self.cfg)

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a, no_restart=True)
        self._actors = []
        if self._owns_ray and ray.is_initialized():
            ray.shutdown()
        self._owns_ray = False

    def pids(self) -> list[int]:
        """The actors' process ids (on this machine when Ray runs here)."""
        import ray

        return list(ray.get([a.pid.remote() for a in self._actors]))

    def _submit(self, jobs: list[Job], keep_trace: bool) -> list:
        return [self._actors[i % len(self._actors)].run.remote(j, keep_trace) for i, j in enumerate(jobs)]

    def map(self, jobs: Sequence[Job | tuple], keep_trace: bool = False, progress=None,
            timeout: float | None = None) -> list[RolloutResult]:
        """Run ``jobs`` on the actors; any failure raises (``map_safe`` abstains instead)."""
        import ray

        full = as_jobs(jobs)
        refs = self._submit(full, keep_trace)
        if progress is None:
            return list(ray.get(refs, timeout=timeout))
        pending, index = list(refs), {r: i for i, r in enumerate(refs)}
        out: list[RolloutResult | None] = [None] * len(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=timeout)
            if not done:
                raise TimeoutError(f"{len(pending)} rollouts still running after {timeout} s")
            out[index[done[0]]] = ray.get(done[0])
            progress(len(refs) - len(pending), len(refs))
        return out  # type: ignore[return-value]

    def map_safe(self, jobs: Sequence[Job | tuple], keep_trace: bool = False,
                 timeout: float | None = None) -> list[RolloutResult | None]:
        """Like ``map``, but a dead actor or the timeout gives None for the jobs it took; those actors are replaced."""
        import ray
        from ray.exceptions import ActorDiedError, ActorUnavailableError, RayActorError

        full = as_jobs(jobs)
        refs = self._submit(full, keep_trace)
        ready, _ = ray.wait(refs, num_returns=len(refs), timeout=timeout)
        ready_set = set(ready)
        results: list[RolloutResult | None] = [None] * len(refs)
        bad_actors: set[int] = set()
        for i, ref in enumerate(refs):
            if ref not in ready_set:  # hung past the batch's timeout
                bad_actors.add(i % len(self._actors))
                continue
            try:
                results[i] = ray.get(ref)
            except (ActorDiedError, ActorUnavailableError, RayActorError):
                bad_actors.add(i % len(self._actors))
        if bad_actors:
            self.infra_failures += sum(r is None for r in results)
            for k in bad_actors:
                ray.kill(self._actors[k], no_restart=True)
                self._actors[k] = self._new_actor()
                self.replaced += 1
        return results


def make_pool(spec: str, cfg: RolloutConfig, workers: int | None = None):
    """The rollout pool ``--rollouts`` names: the local process pool, or Ray actors."""
    from robotxr1_cli.env.pool import RolloutPool

    kind, address = rollouts_spec(spec)
    if kind == "local":
        return RolloutPool(cfg, workers)
    return RayRolloutPool(cfg, workers, address)
