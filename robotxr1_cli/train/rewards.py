"""Reward functions with TRL's contract: ``(prompts, completions, **columns) -> list[float | None]``.

MPC role (the paper's reward): R = R_drive + R_fmt + R_param, three functions so
that each is logged on its own.

- ``R_fmt``: the mean over the tags ``reasoning`` and ``answer`` of [exactly
  one opening and one closing tag].
- ``R_param``: upstream's name score when a parameter dict was extracted
  (1 per real name, 0.5 per near-miss such as ``q_alpha``, 0 per unknown
  name, averaged), else 0.
- ``R_drive``: the parameters rolled out under the paper's protocol on the
  prompt's track (the ``track`` column; the pool's track without one), each
  distinct set once per track and run: the simulator is deterministic;
  max((E_MPC - E_LLM) / E_MPC, floor) against the default parameters' error
  for the same prompt on the same track. A wall collision is a real outcome (the metric's
  penalty 69); an answer with no parameters scores the floor. An
  infrastructure failure (a dead worker, a timeout) returns None: TRL
  leaves that completion out instead of learning from a fake penalty.
  Smoothing is scored by the E_S convention ``smooth`` names (grpo-mpc's
  ``--smooth-metric``: the raw IMU ``E_S_imu`` by default, which ranks
  smoothing answers above doing nothing on Circle; docs/training.md).

Decision role: ``R_accuracy`` (1 when the True/False answer matches the rule
label) and ``R_fmt`` over ``reasoning``, ``explanation``, ``answer``.

Each reward is a class (picklable; ``__name__`` is the logged metric).
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from robotxr1_cli.env.behaviours import METRIC_OF
from robotxr1_cli.env.metrics import rmse
from robotxr1_cli.env.pool import RolloutPool
from robotxr1_cli.env.ray_pool import RayRolloutPool
from robotxr1_cli.env.sim.simulator import COL
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.llm.parsing import MPC_TAGS, format_score, parse_decision, parse_mpc
from robotxr1_cli.params import param_key

# E_S conventions a training reward may score smoothing by (the rollouts compute them all; env/metrics.py)
SMOOTH_METRICS = ("E_S", "E_S_imu", "E_S_lat", "E_S_ax")


def completion_text(completion) -> str:
    """The text of one completion: a string, or a conversational list of messages."""
    if isinstance(completion, str):
        return completion
    if isinstance(completion, list) and completion:
        last = completion[-1]
        return str(last.get("content", "")) if isinstance(last, dict) else str(last)
    return ""


class FormatReward:
    """R_fmt: per completion, the fraction of ``tags`` that open and close exactly once."""

    def __init__(self, tags: tuple[str, ...] = MPC_TAGS):
        self.tags = tags
        self.__name__ = "r_fmt"

    def __call__(self, prompts, completions, **_) -> list[float]:
        return [format_score(completion_text(c), self.tags) for c in completions]


class ParamReward:
    """R_param: per completion, the parsed dict's name score (0 when no parameter dict was extracted)."""

    __name__ = "r_param"

    def __call__(self, prompts, completions, **_) -> list[float]:
        out = []
        for c in completions:
            p = parse_mpc(completion_text(c))
            out.append(p.name_score if p.ok else 0.0)
        return out


class AccuracyReward:
    """R_accuracy: 1 per completion whose parsed True/False equals its ``label`` column, else 0."""

    __name__ = "r_accuracy"

    def __call__(self, prompts, completions, label, **_) -> list[float]:
        return [float(parse_decision(completion_text(c)).answer is bool(y)) for c, y in zip(completions, label)]


@dataclass
class DriveStats:
    """What the last call cost and found (read by the trainer's step log)."""

    seconds: float = 0.0
    rollouts: int = 0  # parameter sets rolled out in this call (the others came from the run's cache)
    crashes: int = 0
    unparsed: int = 0
    infra_failures: int = 0
    records: list[dict] = field(default_factory=list)


@dataclass(frozen=True)
class Drive:
    """What one parameter set did under the protocol: its metrics and its s-speed trace (for any E_V)."""

    metrics: dict
    crashed: bool
    s_speed: np.ndarray

    def error(self, behaviour: str, reference: float, smooth: str = "E_S") -> float:
        """The behaviour's error of this drive: its metric, or for speed the s-speed RMSE against ``reference`` (m/s);
        ``smooth`` names the E_S convention that scores smoothing (``E_S``, ``E_S_imu``, ``E_S_lat``, ``E_S_ax``).

        A crashed drive scores its metric (the penalty) whatever the behaviour.
        """
        if behaviour == "smooth":
            return float(self.metrics[smooth])
        if self.crashed or behaviour != "speed":
            return float(self.metrics[METRIC_OF[behaviour]])
        return rmse(self.s_speed - reference)


class DriveReward:
    """R_drive on a RolloutPool that lives as long as the trainer.

    A rollout does not depend on the requested speed (only E_V's reference
    does), and the simulator is deterministic: each distinct parameter set
    is rolled out once per track and run and kept (``cache`` entries, least
    recently used out first), the default parameters' drive on a track
    serves the baseline of every prompt on it. Every call leaves one record
    per completion in ``stats.records``.
    """

    __name__ = "r_drive"

    def __init__(self, pool: RolloutPool | RayRolloutPool, floor: float = -4.0, timeout: float | None = 120.0, cache: int = 4096,
                 smooth: str = "E_S"):
        if smooth not in SMOOTH_METRICS:
            raise BadConfig(f"unknown smoothness metric '{smooth}'; use one of {', '.join(SMOOTH_METRICS)}")
        self.pool = pool
        self.smooth = smooth
        self.floor = floor
        self.timeout = timeout
        self.cache_size = cache
        self.drives: OrderedDict[str, Drive] = OrderedDict()
        self.stats = DriveStats()
        self._fmt, self._param = FormatReward(MPC_TAGS), ParamReward()

    @staticmethod
    def _key(params: dict, track: str) -> str:
        return f"{track}|{param_key(params)}"

    def _drive_all(self, jobs: list[tuple[dict, str]]) -> int:
        """Roll out the (parameters, track) pairs not seen yet (in parallel); returns how many ran."""
        todo: dict[str, tuple[dict, str]] = {}
        for p, t in jobs:
            k = self._key(p, t)
            if k in self.drives:
                self.drives.move_to_end(k)
            else:
                todo.setdefault(k, (p, t))
        if not todo:
            return 0
        results = self.pool.map_safe([(p, None, t) for p, t in todo.values()], keep_trace=True, timeout=self.timeout)
        for k, res in zip(todo, results):
            if res is None:
                continue  # an infrastructure failure: not cached, so a later batch tries again
            s_speed = res.trace[:, COL["s_speed"]].copy() if res.trace is not None and len(res.trace) else np.zeros(0)
            self.drives[k] = Drive(dict(res.metrics), bool(res.crashed), s_speed)
        while len(self.drives) > self.cache_size:
            self.drives.popitem(last=False)
        return len(todo)

    def baseline(self, behaviour: str, reference: float, track: str | None = None) -> float | None:
        """The default parameters' error for a behaviour on ``track`` (default: the pool's); None if not driven yet."""
        d = self.drives.get(self._key({}, track or self.pool.cfg.track))
        return d.error(behaviour, reference, self.smooth) if d else None

    def __call__(self, prompts, completions, behaviour, reference, track=None, **kw) -> list[float | None]:
        t0 = time.perf_counter()
        texts = [completion_text(c) for c in completions]
        parses = [parse_mpc(t) for t in texts]
        tracks = [t or self.pool.cfg.track for t in (track or [None] * len(texts))]
        # each call asks for its tracks' default drives too: a baseline is always among the freshest entries
        jobs: list[tuple[dict, str]] = [({}, t) for t in dict.fromkeys(tracks)]
        ran = self._drive_all(jobs + [(p.params, t) for p, t in zip(parses, tracks) if p.params is not None])
        out: list[float | None] = []
        records = []
        crashes = unparsed = infra = 0
        for text, p, b, ref, t in zip(texts, parses, behaviour, reference, tracks):
            ref = float(ref)
            base = self.baseline(b, ref, t)
            rec = {"behaviour": b, "reference": ref, "track": t, "completion": text, "params": p.params,
                   "changes": p.changes, "parse_error": p.error, "rollout_error": None, "crashed": None, "error": None,
                   "baseline": base}
            if p.params is None:
                unparsed += 1
                r_drive: float | None = self.floor
            else:
                d = self.drives.get(self._key(p.params, t))
                if d is None or base is None:
                    infra += 1
                    rec["rollout_error"] = "infrastructure failure (worker died or timed out)"
                    r_drive = None
                else:
                    err = d.error(b, ref, self.smooth)
                    crashes += int(d.crashed)
                    rec.update(crashed=d.crashed, error=err)
                    r_drive = max((base - err) / base, self.floor) if base > 0 else 0.0
            rec["r_drive"] = r_drive
            out.append(r_drive)
            records.append(rec)
        for rec, f, q in zip(records, self._fmt(prompts, completions), self._param(prompts, completions)):
            rec["r_fmt"], rec["r_param"] = f, q
        self.stats = DriveStats(time.perf_counter() - t0, ran, crashes, unparsed, infra, records)
        return out
