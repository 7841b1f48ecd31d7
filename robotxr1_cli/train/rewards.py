"""Reward functions with TRL's contract: ``(prompts, completions, **columns) -> list[float | None]``.

MPC role (SPEC section 5): R = R_drive + R_fmt + R_param, three functions so
that each is logged on its own.

- ``R_fmt``: the mean over the tags ``reasoning`` and ``answer`` of [exactly
  one opening and one closing tag].
- ``R_param``: upstream's name score when a parameter dict was extracted
  (1 per real name, 0.5 per near-miss such as ``q_alpha``, 0 per unknown
  name, averaged), else 0.
- ``R_drive``: the parameters rolled out under the paper's protocol;
  max((E_MPC - E_LLM) / E_MPC, floor) against the default parameters' error
  for the same prompt. A wall collision is a real outcome (the metric's
  penalty 69); an answer with no parameters scores the floor. An
  infrastructure failure (a dead worker, a timeout) returns None: TRL
  leaves that completion out instead of learning from a fake penalty.

Decision role: ``R_accuracy`` (1 when the True/False answer matches the rule
label) and ``R_fmt`` over ``reasoning``, ``explanation``, ``answer``.

Each reward is a class (picklable; ``__name__`` is the logged metric).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from robotxr1_cli.env.behaviours import METRIC_OF
from robotxr1_cli.env.rollout import RolloutPool
from robotxr1_cli.llm.parsing import format_score, parse_decision, parse_mpc

MPC_TAGS = ("reasoning", "answer")
DECISION_TAGS = ("reasoning", "explanation", "answer")


def completion_text(completion) -> str:
    """The text of one completion: a string, or a conversational list of messages."""
    if isinstance(completion, str):
        return completion
    if isinstance(completion, list) and completion:
        last = completion[-1]
        return str(last.get("content", "")) if isinstance(last, dict) else str(last)
    return ""


class FormatReward:
    def __init__(self, tags: tuple[str, ...] = MPC_TAGS):
        self.tags = tags
        self.__name__ = "r_fmt"

    def __call__(self, prompts, completions, **_) -> list[float]:
        return [format_score(completion_text(c), self.tags) for c in completions]


class ParamReward:
    __name__ = "r_param"

    def __call__(self, prompts, completions, **_) -> list[float]:
        out = []
        for c in completions:
            p = parse_mpc(completion_text(c))
            out.append(p.name_score if p.ok else 0.0)
        return out


class AccuracyReward:
    __name__ = "r_accuracy"

    def __call__(self, prompts, completions, label, **_) -> list[float]:
        return [float(parse_decision(completion_text(c)).answer is bool(y)) for c, y in zip(completions, label)]


@dataclass
class DriveStats:
    """What the last call cost and found (read by the trainer's step log)."""

    seconds: float = 0.0
    rollouts: int = 0  # distinct parameter sets (and baselines) rolled out
    crashes: int = 0
    unparsed: int = 0
    infra_failures: int = 0
    records: list[dict] = field(default_factory=list)


class DriveReward:
    """R_drive on a RolloutPool that lives as long as the trainer.

    Identical parameter sets in a batch are rolled out once; the default
    parameters' error per (behaviour, reference) is computed once and cached.
    Every call leaves one record per completion in ``stats.records``.
    """

    __name__ = "r_drive"

    def __init__(self, pool: RolloutPool, floor: float = -4.0, timeout: float | None = 120.0):
        self.pool = pool
        self.floor = floor
        self.timeout = timeout
        self.baselines: dict[tuple[str, float], float] = {}
        self.stats = DriveStats()
        self._fmt, self._param = FormatReward(MPC_TAGS), ParamReward()

    @staticmethod
    def _job_key(params: dict, v_request: float | None) -> str:
        return repr((sorted(params.items()), v_request))

    def __call__(self, prompts, completions, behaviour, reference, **kw) -> list[float | None]:
        t0 = time.perf_counter()
        texts = [completion_text(c) for c in completions]
        parses = [parse_mpc(t) for t in texts]
        v_req = [float(r) if b == "speed" else None for b, r in zip(behaviour, reference)]
        # baselines first (cached), then each distinct parameter set once
        need = sorted({(b, v) for b, v in zip(behaviour, v_req) if (b, v or 0.0) not in self.baselines},
                      key=lambda x: (x[0], x[1] or 0.0))
        jobs: list[tuple[dict, float | None]] = []
        index: dict[str, int] = {}
        wanted = [({}, v) for _, v in need] + [(p.params, v) for p, v in zip(parses, v_req) if p.ok]
        for params, v in wanted:
            k = self._job_key(params, v)
            if k not in index:
                index[k] = len(jobs)
                jobs.append((params, v))
        results = self.pool.map_safe(jobs, timeout=self.timeout) if jobs else []
        for b, v in need:
            r = results[index[self._job_key({}, v)]]
            if r is not None:
                self.baselines[(b, v or 0.0)] = float(r.metrics[METRIC_OF[b]])
        out: list[float | None] = []
        records = []
        crashes = unparsed = infra = 0
        for i, (text, p, b, v) in enumerate(zip(texts, parses, behaviour, v_req)):
            base = self.baselines.get((b, v or 0.0))
            rec = {"behaviour": b, "reference": float(reference[i]), "completion": text, "params": p.params,
                   "changes": p.changes, "parse_error": p.error, "rollout_error": None, "crashed": None,
                   "error": None, "baseline": base}
            if not p.ok:
                unparsed += 1
                r_drive: float | None = self.floor
            else:
                res = results[index[self._job_key(p.params, v)]]
                if res is None or base is None:
                    infra += 1
                    rec["rollout_error"] = "infrastructure failure (worker died or timed out)"
                    r_drive = None
                else:
                    err = float(res.metrics[METRIC_OF[b]])
                    crashes += int(res.crashed)
                    rec.update(crashed=res.crashed, error=err)
                    r_drive = max((base - err) / base, self.floor) if base > 0 else 0.0
            rec["r_drive"] = r_drive
            out.append(r_drive)
            records.append(rec)
        fmt = self._fmt(prompts, completions)
        par = self._param(prompts, completions)
        for rec, f, q in zip(records, fmt, par):
            rec["r_fmt"], rec["r_param"] = f, q
        self.stats = DriveStats(time.perf_counter() - t0, len(jobs), crashes, unparsed, infra, records)
        return out
