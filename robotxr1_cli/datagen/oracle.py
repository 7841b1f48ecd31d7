"""`rxr oracle`: the best MPC parameters per behaviour, found by CMA-ES on the rollout metric.

It is the project's teacher (SFT answers without a cloud model) and its
ceiling (what any parameter choice can reach on a track). For each
behaviour the optimiser searches the parameters that matter for it (the
others keep their defaults), starting from the hand-found set. The speed
behaviour is solved on a grid of requested speeds, with v_min and v_max
searched as offsets from the requested speed, so the answer for any speed
is interpolated between grid points. Results are cached as JSON with their
errors, the baseline, and the search history.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from robotxr1_cli import __version__
from robotxr1_cli.env.behaviours import BEHAVIOURS, METRIC_OF
from robotxr1_cli.env.metrics import CRASH_PENALTY, improvement
from robotxr1_cli.env.pool import RolloutPool
from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.params import BY_NAME, DEFAULTS, clamp

# parameters searched per behaviour; 'dv_min'/'dv_max' are offsets from the requested speed
SEARCH = {
    "centerline": ("qn", "qalpha", "track_safety_margin", "v_max", "qv", "qddelta", "alat_max"),
    "speed": ("dv_min", "dv_max", "qv", "qac", "a_min", "a_max", "alat_max", "qn"),
    "reverse": ("v_min", "v_max", "qv", "qn", "qalpha", "track_safety_margin"),
    "smooth": ("v_max", "alat_max", "a_min", "a_max", "qac", "qddelta", "qn", "qalpha"),
}
OFFSET_RANGE = {"dv_min": (-2.0, 0.5), "dv_max": (-0.5, 1.0)}
START = {  # the hand-found sets (datasets/params/hand_tuned.json) as starting points
    "centerline": {"qn": 0.0, "track_safety_margin": 1.0},
    "speed": {"dv_min": -1.5, "dv_max": 0.0},
    "reverse": {"v_min": -2.0, "v_max": -1.0},
    "smooth": {"v_max": 1.5},
}
SPEED_GRID = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)


def _bounds(name: str) -> tuple[float, float]:
    if name in OFFSET_RANGE:
        return OFFSET_RANGE[name]
    return float(BY_NAME[name].low), float(BY_NAME[name].high)


def decode(behaviour: str, z: np.ndarray, ref: float | None) -> dict:
    """Unit-cube point -> parameter dict (offsets resolved against ``ref``)."""
    out = {}
    for name, u in zip(SEARCH[behaviour], np.clip(z, 0.0, 1.0)):
        lo, hi = _bounds(name)
        v = lo + float(u) * (hi - lo)
        if name in OFFSET_RANGE:
            out["v_min" if name == "dv_min" else "v_max"] = v + (ref or 0.0)
        else:
            out[name] = v
    for k in list(out):
        out[k] = round(clamp(k, out[k]), 4)
    if out.get("v_min", DEFAULTS["v_min"]) > out.get("v_max", DEFAULTS["v_max"]):
        out["v_min"] = out.get("v_max", DEFAULTS["v_max"])
    return out


def encode(behaviour: str, params: dict, ref: float | None) -> np.ndarray:
    """Parameter dict -> unit-cube point of a behaviour's search (inverse of ``decode``; missing names: defaults)."""
    z = []
    for name in SEARCH[behaviour]:
        lo, hi = _bounds(name)
        if name in OFFSET_RANGE:
            v = params.get(name, (DEFAULTS["v_min"] if name == "dv_min" else DEFAULTS["v_max"]) - (ref or 0.0))
        else:
            v = params.get(name, DEFAULTS[name])
        z.append((float(v) - lo) / (hi - lo))
    return np.clip(np.array(z), 0.0, 1.0)


@dataclass
class OracleConfig:
    """Settings of one oracle run: track, behaviours, rollout budget, speed grid, workers, seed, CMA-ES step size."""

    track: str = "circle"
    behaviours: tuple[str, ...] = BEHAVIOURS
    budget: int = 1600  # rollouts in all
    speeds: tuple[float, ...] = SPEED_GRID
    workers: int | None = None
    seed: int = 0
    sigma: float = 0.25

    def __post_init__(self):
        bad = set(self.behaviours) - set(BEHAVIOURS)
        if bad:
            raise BadConfig(f"unknown --behaviour {sorted(bad)}; use {', '.join(BEHAVIOURS)}")
        if self.budget < 8 * len(self.tasks()):
            raise BadConfig(f"--max-rollouts {self.budget} is too small: at least 8 rollouts per task ({len(self.tasks())} tasks)")

    def command(self) -> str:
        """The ``rxr oracle`` command line that reproduces these results."""
        cmd = f"rxr oracle --track {self.track} --max-rollouts {self.budget} --seed {self.seed}"
        if tuple(self.speeds) != SPEED_GRID:
            cmd += " --speeds " + ",".join(f"{v:g}" for v in self.speeds)
        if tuple(self.behaviours) != BEHAVIOURS:
            cmd += "".join(f" --behaviour {b}" for b in self.behaviours)
        return cmd

    def tasks(self) -> list[tuple[str, float | None]]:
        """The (behaviour, requested speed) pairs to search: one per grid speed for ``speed``, else speed None."""
        out: list[tuple[str, float | None]] = []
        for b in self.behaviours:
            out += [(b, v) for v in self.speeds] if b == "speed" else [(b, None)]
        return out


# Centerline and smooth driving still have to drive: a car that crawls scores E_S ~ 0 and says nothing about
# smoothness. Below this mean speed a candidate scores the crash penalty.
MIN_MEAN_SPEED = {"centerline": 1.0, "smooth": 1.0}


def _metric(res, behaviour: str) -> float:
    if res.metrics.get("mean_speed", 0.0) < MIN_MEAN_SPEED.get(behaviour, -math.inf):
        return float(CRASH_PENALTY)
    return float(res.metrics[METRIC_OF[behaviour]])


def optimise(cfg: OracleConfig, progress=None) -> dict:
    """The best parameters per task found by CMA-ES within the rollout budget, with baselines and search history."""
    import cma  # only the search needs it

    t0 = time.perf_counter()
    tasks = cfg.tasks()
    # budget shares: each speed point counts half a behaviour, the others one
    weight = {t: (0.5 if t[0] == "speed" else 1.0) for t in tasks}
    share = {t: max(8, int(cfg.budget * w / sum(weight.values()))) for t, w in weight.items()}
    total = sum(share.values())
    done = 0
    results: dict = {"track": cfg.track, "budget": cfg.budget, "seed": cfg.seed, "speeds": list(cfg.speeds),
                     "min_mean_speed": MIN_MEAN_SPEED, "version": __version__, "command": cfg.command(),
                     "behaviours": {}}
    rcfg = RolloutConfig(track=cfg.track, seed=cfg.seed)
    with RolloutPool(rcfg, cfg.workers) as pool:
        # baselines: the default parameters, scored by the plain metric
        base = {(b, v): float(r.metrics[METRIC_OF[b]]) for (b, v), r in zip(tasks, pool.map([({}, v) for _, v in tasks]))}
        for b, v in tasks:
            n_dim = len(SEARCH[b])
            x0 = encode(b, START.get(b, {}), v)
            es = cma.CMAEvolutionStrategy(x0, cfg.sigma, {"bounds": [0, 1], "seed": cfg.seed + 1, "verbose": -9,
                                                          "popsize": max(6, 4 + int(3 * math.log(n_dim)))})
            best_p = decode(b, x0, v)
            first = pool.map([(best_p, v)])[0]
            best_e, used, history = _metric(first, b), 1, []
            while used < share[(b, v)]:
                zs = es.ask()
                zs = zs[: share[(b, v)] - used] if used + len(zs) > share[(b, v)] else zs
                cands = [decode(b, np.asarray(z), v) for z in zs]
                errs = [_metric(r, b) for r in pool.map([(c, v) for c in cands])]
                used += len(cands)
                if len(zs) == es.popsize:
                    es.tell(zs, errs)
                k = int(np.argmin(errs))
                if errs[k] < best_e:
                    best_e, best_p = errs[k], cands[k]
                history.append(round(best_e, 4))
                done += len(cands)
                if progress:
                    progress(min(done, total), total)
            entry = {"params": best_p, "error": best_e, "baseline": base[(b, v)],
                     "improvement_pct": improvement(base[(b, v)], best_e),
                     "rollouts": used, "history": history}
            if b == "speed":
                results["behaviours"].setdefault("speed", {"metric": "E_V", "grid": []})["grid"].append({"speed": v, **entry})
            else:
                results["behaviours"][b] = {"metric": METRIC_OF[b], **entry}
    results["wall_seconds"] = round(time.perf_counter() - t0, 1)
    return results
