"""The paper's metrics over a recorded trace, and improvement over the default.

Each metric is an RMSE over the recorded 50 Hz samples: E_C distance to the
centerline, E_V s-speed minus the requested speed, E_R s-speed minus -1 m/s,
E_S IMU acceleration magnitude sqrt(ax^2 + ay^2). A wall collision scores
every metric the penalty 69.
"""

from __future__ import annotations

import numpy as np

from robotxr1_cli.env.behaviours import BehaviourPrompt
from robotxr1_cli.env.sim.simulator import COL

CRASH_PENALTY = 69.0
NOTHING_RECORDED = 69.69  # upstream's score for a paper-protocol test that recorded no sample
# which acceleration E_S measures (the headline); the others are reported beside it in every rollout
E_S_CONVENTION = "E_S_lat"


def rmse(x) -> float:
    """The root mean square of ``x`` (NaN for an empty array)."""
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def metrics(trace: np.ndarray, track, v_request: float | None = None) -> dict[str, float]:
    """All metrics of one recorded trace (rows of simulator samples)."""
    s, d = trace[:, COL["s"]], trace[:, COL["d"]]
    vs = trace[:, COL["s_speed"]]
    ax, ay, ay_c = trace[:, COL["ax"]], trace[:, COL["ay"]], trace[:, COL["ay_c"]]
    smooth = {
        "E_S_imu": rmse(np.hypot(ax, ay_c - ay)),  # what the open-source F1TENTH simulator's IMU publishes
        "E_S_lat": rmse(np.hypot(ax, ay)),  # lateral acceleration without the centripetal term
        "E_S_ax": rmse(ax),  # longitudinal only
    }
    out = {
        "E_C": rmse(track.centerline_distance(s, d)),
        "E_R": rmse(vs + 1.0),
        "E_S": smooth[E_S_CONVENTION],
        **smooth,
        "E_raceline": rmse(d),
        "mean_speed": float(np.mean(vs)),
    }
    if v_request is not None:
        out["E_V"] = rmse(vs - v_request)
    return out


def error_of(prompt: BehaviourPrompt, m: dict[str, float]) -> float:
    """The error a prompt is scored by: its own metric (E_C, E_V, E_R or E_S) from a metrics dict."""
    return m[prompt.metric]


def prompt_error(res, prompt: BehaviourPrompt, track) -> float:
    """One prompt's error from a rollout: its metric, against its requested speed.

    Training protocol: a crash scores the penalty. Paper protocol: the metric over its window of the trace
    (the second lap, or the reverse seconds), 69.69 when that window is empty.
    """
    ref = prompt.reference if prompt.metric == "E_V" else None
    if res.protocol == "paper":
        a, b = res.windows["reverse" if prompt.metric == "E_R" else "lap"]
        if b <= a:
            return NOTHING_RECORDED
        v = error_of(prompt, metrics(res.trace[a:b], track, ref))
        return v if np.isfinite(v) else NOTHING_RECORDED
    if res.crashed:
        return error_of(prompt, res.metrics)
    return error_of(prompt, metrics(res.trace, track, ref))


def improvement(base: float, err: float) -> float:
    """Per cent improvement of ``err`` over the default's ``base`` (the paper's (E_MPC - E_LLM) / E_MPC)."""
    return 100.0 * (base - err) / base if base > 0 else 0.0
