"""eval-control: the paper's Table 2 (control adaptability) for any parameter source.

Every prompt of the behaviour set gets parameters from the model; each is
rolled out on the track under the standard protocol and compared with the
default-parameter baseline. Improvement = (E_MPC - E_model) / E_MPC per
prompt; per behaviour the mean over its prompts (extraction failures left
out and counted); the headline is the mean over the four behaviours.

With ``verify`` each answer is also checked on the digital twin (``env.twin``) from the protocol's start,
one lap ahead: a rejected answer keeps the default parameters. That shielded result is reported beside
the model's own (``ControlReport.verified``), never in its place.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass, field, fields, replace

import numpy as np

from robotxr1_cli.env.behaviours import BEHAVIOURS, SET_FOR_TRACK, BehaviourPrompt, load_set, set_for_track
from robotxr1_cli.env.families import ensure
from robotxr1_cli.env.metrics import improvement, prompt_error
from robotxr1_cli.env.pool import rollout_many
from robotxr1_cli.env.rollout import PROTOCOLS, RolloutConfig, RolloutResult
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.env.twin import TwinConfig, Verdict, check_from_start, intent_of, rejection_feedback, with_feedback
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.params import param_key
from robotxr1_cli.sources import ParamSource, resolve_source

PROMPT_FIELDS = ("prompt", "reference", "baseline", "error", "improvement_pct", "params", "crashed", "contacts")


@dataclass(frozen=True)
class PromptResult:
    """One prompt of the set: the default's error on it, and the model's parameters and error (None: no parameters)."""

    behaviour: str
    prompt: str
    metric: str
    reference: float
    baseline: float
    paper_baseline: float | None
    error: float | None = None
    improvement_pct: float | None = None
    params: dict | None = None
    crashed: bool | None = None
    extraction_failure: bool = True
    solver_failures: int | None = None
    contacts: int | None = None  # wall contacts in the drive (training protocol: 1 for the crash that ended it)
    trace: np.ndarray | None = field(default=None, repr=False)  # the model's drive (with keep_traces)
    base_trace: np.ndarray | None = field(default=None, repr=False)  # the default's drive
    twin_ok: bool | None = None  # --verify: the twin's verdict on the answer (None: not checked)
    twin_reason: str | None = None

    def summary(self) -> dict:
        """The prompt as the JSON report lists it under its behaviour."""
        return {k: getattr(self, k) for k in PROMPT_FIELDS}

    def row(self) -> dict:
        """One CSV row: every field but the traces."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("trace", "base_trace")}


@dataclass
class ControlReport:
    """eval-control's result: the summary per behaviour (the paper's Table 2) and every prompt's result."""

    track: str
    model: str
    improvement_pct: float | None
    extraction_failures: int
    wall_seconds: float
    rollouts: int
    behaviours: dict[str, dict]  # behaviour -> metric, baselines, error, improvement_pct, failures, prompts
    prompts: list[PromptResult]
    protocol: str = "paper"
    verified: dict | None = None  # --verify: the shielded result per behaviour, rejections and their reasons

    def prompts_of(self, behaviour: str) -> list[PromptResult]:
        return [p for p in self.prompts if p.behaviour == behaviour]

    def to_json(self) -> dict:
        """The report as ``--json`` writes it (non-finite numbers as null)."""
        out = {"track": self.track, "model": self.model, "protocol": self.protocol, "improvement_pct": self.improvement_pct,
               "extraction_failures": self.extraction_failures, "wall_seconds": self.wall_seconds,
               "rollouts": self.rollouts, "behaviours": self.behaviours}
        if self.verified is not None:
            out["verified"] = self.verified
        return _finite(out)


@dataclass
class EvalControlConfig:
    """Settings of eval-control: parameter source spec, track, behaviour set (None: the track's), workers, seed."""

    model: str = "default"
    track: str = "grand_tour"
    prompts: str | None = None  # behaviour set: B, B' or a JSON file; None: by track
    workers: int | None = None  # None: all cores
    seed: int = 0
    protocol: str = "paper"  # "paper": upstream's mpc_tester (Table 2); "train": the training reward's rollouts
    verify: bool = False  # also report the answers shielded by the digital twin
    twin_min_speed: float | None = None  # the twin's stall rule (m/s; None: TwinConfig's default, 0: off)
    retries: int = 0  # with verify: a rejected answer is asked again this many times, with the twin's reason

    def __post_init__(self):
        if self.workers is not None and self.workers < 1:
            raise BadConfig(f"--workers must be at least 1, got {self.workers}")
        if self.protocol not in PROTOCOLS:
            raise BadConfig(f"unknown --protocol '{self.protocol}'; use {' or '.join(PROTOCOLS)}")
        if self.twin_min_speed is not None and not (math.isfinite(self.twin_min_speed) and self.twin_min_speed >= 0):
            raise BadConfig(f"--twin-min-speed must be 0 (off) or a positive speed in m/s, got {self.twin_min_speed}")
        if self.retries < 0:
            raise BadConfig(f"--retry must be 0 or more, got {self.retries}")
        if self.retries and not self.verify:
            raise BadConfig("--retry asks again when the twin rejects an answer; add --verify")


def distinct_jobs(param_sets) -> tuple[list[tuple[dict, None]], dict[str, int]]:
    """Rollout jobs for parameter sets (None: skipped): the default first, each distinct set once; and where each is.

    One default rollout serves every prompt's baseline; ``index[param_key(p)]`` is ``p``'s job (0 for ``{}``).
    """
    jobs: list[tuple[dict, None]] = [({}, None)]
    index: dict[str, int] = {param_key({}): 0}
    for p in param_sets:
        if p is not None and param_key(p) not in index:
            index[param_key(p)] = len(jobs)
            jobs.append((p, None))
    return jobs, index


GEN_BATCH = 4  # prompts per language-model call: batched decoding, and a progress bar that moves


class EvalMemo:
    """Rollouts and twin verdicts kept across evaluations in one process: the simulator is deterministic, so a
    parameter set another model already gave on the same track and protocol is not driven again."""

    def __init__(self, size: int = 256):
        self.size = size  # drives kept, least recently used out first (a Grand Tour trace is about 1 MB)
        self.rollouts: OrderedDict[tuple[str, str], RolloutResult] = OrderedDict()
        self.verdicts: dict = {}

    def drive(self, rcfg: RolloutConfig, jobs: list[tuple[dict, None]], workers: int | None,
              progress=None) -> list[RolloutResult]:
        """``rollout_many`` for the jobs not driven yet under ``rcfg``; every job's result, in order."""
        scope = repr(rcfg)
        todo = [j for j in jobs if (scope, param_key(j[0])) not in self.rollouts]
        for j, r in zip(todo, rollout_many(rcfg, todo, workers, keep_trace=True, progress=progress) if todo else []):
            self.rollouts[(scope, param_key(j[0]))] = r
        out = []
        for j in jobs:
            self.rollouts.move_to_end((scope, param_key(j[0])))
            out.append(self.rollouts[(scope, param_key(j[0]))])
        while len(self.rollouts) > self.size:
            self.rollouts.popitem(last=False)
        return out


def run_eval_control(cfg: EvalControlConfig, model: ParamSource | None = None, progress=None,
                     keep_traces: bool = False, gen_progress=None, memo: EvalMemo | None = None) -> ControlReport:
    """``progress(done, total)`` follows the rollouts, ``gen_progress(done, total)`` the source's answers; ``memo``
    keeps rollouts and verdicts for the next call (the tiny pipeline evaluates many models on one track)."""
    t0 = time.perf_counter()
    ensure([cfg.track])  # a generated family's track (mixed-3) is written on first use
    model = model or resolve_source(cfg.model, track=cfg.track)
    prompts: list[BehaviourPrompt] = load_set(cfg.prompts) if cfg.prompts else set_for_track(cfg.track)
    chosen: list[dict | None] = []  # None marks an extraction failure
    for i in range(0, len(prompts), GEN_BATCH):
        chosen += model.params_for_batch(prompts[i:i + GEN_BATCH])
        if gen_progress:
            gen_progress(len(chosen), len(prompts))
    rcfg = RolloutConfig(track=cfg.track, seed=cfg.seed, protocol=cfg.protocol)
    jobs, index = distinct_jobs(chosen)
    if memo is None:
        results = rollout_many(rcfg, jobs, cfg.workers, keep_trace=True, progress=progress)
    else:
        results = memo.drive(rcfg, jobs, cfg.workers, progress)
    track = load_track(cfg.track)

    base_res = results[0]
    # the paper's numbers belong to B on Circle and B' on the Grand Tour only
    paper_ok = cfg.track in SET_FOR_TRACK and (cfg.prompts is None or cfg.prompts == SET_FOR_TRACK[cfg.track])
    rows: list[PromptResult] = []
    for prompt, p in zip(prompts, chosen):
        base = prompt_error(base_res, prompt, track)
        row = PromptResult(prompt.behaviour, prompt.prompt, prompt.metric, prompt.reference, base,
                           prompt.paper_default_error if paper_ok else None)
        if p is not None:
            res = results[index[param_key(p)]]
            err = prompt_error(res, prompt, track)
            row = replace(row, error=err, improvement_pct=improvement(base, err), params=p, crashed=res.crashed, contacts=res.contacts,
                          extraction_failure=False, solver_failures=res.solver_failures)
            if keep_traces:
                row = replace(row, trace=res.trace, base_trace=base_res.trace)
        rows.append(row)
    behaviours: dict[str, dict] = {}
    for b in BEHAVIOURS:
        br = [r for r in rows if r.behaviour == b]
        if not br:
            continue
        ok = [r for r in br if not r.extraction_failure]
        paper = [r.paper_baseline for r in br if r.paper_baseline is not None]
        behaviours[b] = {
            "metric": br[0].metric,
            "paper_baseline": float(np.mean(paper)) if paper else None,
            "baseline": float(np.mean([r.baseline for r in br])),
            "error": float(np.mean([r.error for r in ok])) if ok else None,
            "improvement_pct": float(np.mean([r.improvement_pct for r in ok])) if ok else None,
            "failures": len(br) - len(ok),
            "wall_hits": sum(bool(r.contacts) for r in ok),  # prompts whose drive touched a wall
            "prompts": [r.summary() for r in br],
        }
    verified = None
    if cfg.verify:
        tcfg = TwinConfig() if cfg.twin_min_speed is None else TwinConfig(min_speed=cfg.twin_min_speed)
        rows, verified = _shield(rows, rcfg, base_res, cfg.workers, memo.verdicts if memo is not None else None,
                                 tcfg)
        if cfg.retries:
            verified["retry"] = _retry(rows, prompts, model, rcfg, track, base_res, cfg, tcfg, memo)
    imps = [v["improvement_pct"] for v in behaviours.values() if v["improvement_pct"] is not None]
    return ControlReport(cfg.track, getattr(model, "name", cfg.model), float(np.mean(imps)) if imps else None,
                         sum(v["failures"] for v in behaviours.values()), round(time.perf_counter() - t0, 2), len(jobs),
                         behaviours, rows, cfg.protocol, verified)


def _shield(rows: list[PromptResult], rcfg: RolloutConfig, base_res, workers: int | None,
            cache: dict | None = None, tcfg: TwinConfig | None = None) -> tuple[list[PromptResult], dict]:
    """The twin's verdict on every answer from the protocol's start; a rejected answer scores as the defaults."""
    intents = [intent_of(r.behaviour, _v_request(r)) for r in rows]
    verdicts = check_from_start(rcfg, [(r.params, i) for r, i in zip(rows, intents)], workers, cache, tcfg)
    out = [r if v is None else replace(r, twin_ok=v.ok, twin_reason=v.reason) for r, v in zip(rows, verdicts)]
    behaviours, overall = _shielded(out, base_res)
    kinds: dict[str, int] = {}
    for v in verdicts:
        if v is not None and not v.ok:
            kinds[v.kind] = kinds.get(v.kind, 0) + 1
    distinct: list[Verdict] = list({id(v): v for v in verdicts if v is not None}.values())  # one per check run
    checks = [v.check_s for v in distinct]
    tcfg = tcfg or TwinConfig()
    verified = {"improvement_pct": float(np.mean(overall)) if overall else None, "min_speed": tcfg.min_speed,
                "rejected": sum(r.twin_ok is False for r in out), "reasons": kinds,
                "checks": len(distinct), "check_s_median": float(np.median(checks)) if checks else None,
                "check_s_max": float(np.max(checks)) if checks else None, "behaviours": behaviours,
                "prompts": [{"prompt": r.prompt, "ok": r.twin_ok, "reason": r.twin_reason, "problem": v.kind,
                             "driven_m": round(v.driven_m, 3), "driven_s": round(v.driven_s, 3)}
                            for r, v in zip(out, verdicts) if v is not None]}
    return out, verified


def _shielded(out: list[PromptResult], base_res) -> tuple[dict[str, dict], list[float]]:
    """Per behaviour, the result when every answer the twin rejected keeps the defaults; the behaviours' figures."""
    behaviours: dict[str, dict] = {}
    for b in BEHAVIOURS:
        ok = [r for r in out if r.behaviour == b and not r.extraction_failure]
        if not [r for r in out if r.behaviour == b]:
            continue
        # a rejected answer keeps the defaults: the default's error, no improvement, the default's contacts
        errs = [r.error if r.twin_ok and r.error is not None else r.baseline for r in ok]
        imps = [r.improvement_pct if r.twin_ok and r.improvement_pct is not None else 0.0 for r in ok]
        behaviours[b] = {"error": float(np.mean(errs)) if ok else None,
                         "improvement_pct": float(np.mean(imps)) if ok else None,
                         "rejected": sum(not r.twin_ok for r in ok),
                         "wall_hits": sum(bool(r.contacts) if r.twin_ok else bool(base_res.contacts) for r in ok)}
    overall = [float(v["improvement_pct"]) for v in behaviours.values() if v["improvement_pct"] is not None]
    return behaviours, overall


def _retry(rows: list[PromptResult], prompts: list[BehaviourPrompt], model: ParamSource, rcfg: RolloutConfig,
           track, base_res, cfg: EvalControlConfig, tcfg: TwinConfig, memo: EvalMemo | None) -> dict:
    """deploy-chat's --retry on the set: each answer the twin rejected is asked again with the twin's reason in
    the prompt, up to ``cfg.retries`` times; the first answer it accepts drives, and one it rejects every time
    keeps the defaults. Scored on the original prompt, as the first answers are."""
    cur, asked = list(rows), [0] * len(rows)
    for _ in range(cfg.retries):
        todo = [i for i, r in enumerate(cur) if r.twin_ok is False and r.params is not None]
        if not todo:
            break
        again = [replace(prompts[i], prompt=with_feedback(prompts[i].prompt,
                                                          rejection_feedback(cur[i].params or {}, cur[i].twin_reason or "")))
                 for i in todo]
        answers: list[dict | None] = []
        for k in range(0, len(again), GEN_BATCH):
            answers += model.params_for_batch(again[k:k + GEN_BATCH])
        for i in todo:
            asked[i] += 1
        new = [(i, p) for i, p in zip(todo, answers) if p is not None]  # no parameters: the rejected answer stands
        if not new:
            continue
        jobs, index = distinct_jobs([p for _, p in new])
        # jobs[0] is the defaults, driven already: base_res
        results = [base_res] + (rollout_many(rcfg, jobs[1:], cfg.workers, keep_trace=True) if memo is None
                                else memo.drive(rcfg, jobs[1:], cfg.workers))
        verdicts = check_from_start(rcfg, [(p, intent_of(prompts[i].behaviour, _v_request(prompts[i])))
                                           for i, p in new], cfg.workers,
                                    memo.verdicts if memo is not None else None, tcfg)
        for (i, p), v in zip(new, verdicts):
            res = results[index[param_key(p)]]
            err = prompt_error(res, prompts[i], track)
            cur[i] = replace(cur[i], params=p, error=err, improvement_pct=improvement(cur[i].baseline, err),
                             crashed=res.crashed, contacts=res.contacts, solver_failures=res.solver_failures,
                             twin_ok=v is not None and v.ok, twin_reason=None if v is None else v.reason)
    behaviours, overall = _shielded(cur, base_res)
    return {"retries": cfg.retries, "improvement_pct": float(np.mean(overall)) if overall else None,
            "asked_again": sum(asked), "accepted_after_retry": sum(bool(n) and bool(r.twin_ok) for n, r in zip(asked, cur)),
            "rejected": sum(r.twin_ok is False for r in cur), "behaviours": behaviours,
            "prompts": [{"prompt": r.prompt, "asked_again": n, "ok": r.twin_ok, "reason": r.twin_reason,
                         "params": r.params, "improvement_pct": r.improvement_pct}
                        for r, n in zip(cur, asked) if n]}


def _v_request(prompt: BehaviourPrompt | PromptResult) -> float | None:
    """The speed a prompt asks for (E_V's reference), for the twin's stall rule."""
    return prompt.reference if prompt.metric == "E_V" else None


def _finite(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x
