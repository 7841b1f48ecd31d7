"""eval-control: the paper's Table 2 (control adaptability) for any parameter source.

Every prompt of the behaviour set gets parameters from the model; each is
rolled out on the track under the standard protocol and compared with the
default-parameter baseline. Improvement = (E_MPC - E_model) / E_MPC per
prompt; per behaviour the mean over its prompts (extraction failures left
out and counted); the headline is the mean over the four behaviours.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from robotxr1_cli.env.behaviours import BEHAVIOURS, SET_FOR_TRACK, BehaviourPrompt, load_set, set_for_track
from robotxr1_cli.env.metrics import improvement, prompt_error
from robotxr1_cli.env.rollout import RolloutConfig, rollout_many
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.params import param_key
from robotxr1_cli.sources import ParamSource, resolve_source

PROMPT_FIELDS = ("prompt", "reference", "baseline", "error", "improvement_pct", "params", "crashed")


@dataclass
class EvalControlConfig:
    model: str = "default"
    track: str = "grand_tour"
    prompts: str | None = None  # behaviour set: B, B' or a JSON file; None: by track
    workers: int | None = None  # None: all cores
    seed: int = 0

    def __post_init__(self):
        if self.workers is not None and self.workers < 1:
            raise BadConfig(f"--workers must be at least 1, got {self.workers}")


GEN_BATCH = 4  # prompts per language-model call: batched decoding, and a progress bar that moves


def run_eval_control(cfg: EvalControlConfig, model: ParamSource | None = None, progress=None,
                     keep_traces: bool = False, gen_progress=None) -> dict:
    """``progress(done, total)`` follows the rollouts, ``gen_progress(done, total)`` the source's answers."""
    t0 = time.perf_counter()
    model = model or resolve_source(cfg.model, track=cfg.track)
    prompts: list[BehaviourPrompt] = load_set(cfg.prompts) if cfg.prompts else set_for_track(cfg.track)
    chosen: list[dict | None] = []  # None marks an extraction failure
    for i in range(0, len(prompts), GEN_BATCH):
        chosen += model.params_for_batch(prompts[i:i + GEN_BATCH])
        if gen_progress:
            gen_progress(len(chosen), len(prompts))
    rcfg = RolloutConfig(track=cfg.track, seed=cfg.seed)
    # one default rollout serves every prompt's baseline; identical parameter sets run once
    jobs: list[tuple[dict, float | None]] = [({}, None)]
    index: dict[str, int] = {param_key({}): 0}
    for p in chosen:
        if p is not None:
            key = param_key(p)
            if p and key not in index:
                index[key] = len(jobs)
                jobs.append((p, None))
    results = rollout_many(rcfg, jobs, cfg.workers, keep_trace=True, progress=progress)
    track = load_track(cfg.track)

    base_res = results[0]
    # the paper's numbers belong to B on Circle and B' on the Grand Tour only
    paper_ok = cfg.track in SET_FOR_TRACK and (cfg.prompts is None or cfg.prompts == SET_FOR_TRACK[cfg.track])
    rows: list[dict[str, Any]] = []
    for prompt, p in zip(prompts, chosen):
        base = prompt_error(base_res, prompt, track)
        row = {"behaviour": prompt.behaviour, "prompt": prompt.prompt, "metric": prompt.metric,
               "reference": prompt.reference, "baseline": base, "paper_baseline": prompt.paper_default_error if paper_ok else None}
        if p is None:
            row.update(error=None, improvement_pct=None, params=None, crashed=None, extraction_failure=True)
        else:
            res = results[index[param_key(p)]] if p else base_res
            err = prompt_error(res, prompt, track)
            row.update(error=err, improvement_pct=improvement(base, err), params=p, crashed=res.crashed,
                       extraction_failure=False, solver_failures=res.solver_failures)
            if keep_traces:
                row["_trace"] = res.trace
                row["_base_trace"] = base_res.trace
        rows.append(row)
    behaviours: dict[str, dict] = {}
    for b in BEHAVIOURS:
        br = [r for r in rows if r["behaviour"] == b]
        if not br:
            continue
        ok = [r for r in br if not r["extraction_failure"]]
        paper = [r["paper_baseline"] for r in br if r["paper_baseline"] is not None]
        behaviours[b] = {
            "metric": br[0]["metric"],
            "paper_baseline": float(np.mean(paper)) if paper else None,
            "baseline": float(np.mean([r["baseline"] for r in br])),
            "error": float(np.mean([r["error"] for r in ok])) if ok else None,
            "improvement_pct": float(np.mean([r["improvement_pct"] for r in ok])) if ok else None,
            "failures": len(br) - len(ok),
            "prompts": [{k: r[k] for k in PROMPT_FIELDS} | {k: v for k, v in r.items() if k.startswith("_")} for r in br],
        }
    imps = [v["improvement_pct"] for v in behaviours.values() if v["improvement_pct"] is not None]
    return {
        "track": cfg.track,
        "model": getattr(model, "name", cfg.model),
        "improvement_pct": float(np.mean(imps)) if imps else None,
        "extraction_failures": sum(v["failures"] for v in behaviours.values()),
        "wall_seconds": round(time.perf_counter() - t0, 2),
        "rollouts": len(jobs),
        "behaviours": behaviours,
        "_rows": rows,
    }


def public(report: dict) -> dict:
    """The report without private fields (traces, flat rows), ready for JSON."""
    out = {k: v for k, v in report.items() if not k.startswith("_")}
    out["behaviours"] = {
        b: {**v, "prompts": [{k: x for k, x in p.items() if not k.startswith("_")} for p in v["prompts"]]}
        for b, v in report["behaviours"].items()
    }
    return _finite(out)


def _finite(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x
