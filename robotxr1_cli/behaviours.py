"""Behaviour sets (B on Circle, B' on the Grand Tour) and the paper's metrics.

Each metric is an RMSE over the recorded 50 Hz samples:
E_C distance to the centerline, E_V s-speed minus the requested speed,
E_R s-speed minus -1 m/s, E_S IMU acceleration magnitude sqrt(ax^2 + ay^2).
The IMU follows physics (ay includes vx * yaw rate): see README "Metrics"
for how that compares with the paper's E_S.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robotxr1_cli.errors import BadData
from robotxr1_cli.paths import DATASETS_DIR
from robotxr1_cli.sim.simulator import COL

BEHAVIOURS = ("centerline", "speed", "reverse", "smooth")
METRIC_OF = {"centerline": "E_C", "speed": "E_V", "reverse": "E_R", "smooth": "E_S"}
CRASH_PENALTY = 69.0
SETS_DIR = DATASETS_DIR / "behaviours"
SETS = {"B": SETS_DIR / "train_circle.json", "B'": SETS_DIR / "eval_grand_tour.json"}
SET_FOR_TRACK = {"circle": "B", "grand_tour": "B'"}


@dataclass(frozen=True)
class BehaviourPrompt:
    behaviour: str
    metric: str
    reference: float
    prompt: str
    paper_default_error: float | None = None


def rmse(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def metrics(trace: np.ndarray, track, v_request: float | None = None) -> dict[str, float]:
    """All metrics of one recorded trace (rows of simulator samples)."""
    s, d = trace[:, COL["s"]], trace[:, COL["d"]]
    vs = trace[:, COL["s_speed"]]
    acc = np.hypot(trace[:, COL["ax"]], trace[:, COL["ay"]])
    out = {
        "E_C": rmse(track.centerline_distance(s, d)),
        "E_R": rmse(vs + 1.0),
        "E_S": rmse(acc),
        "E_S_ax": rmse(trace[:, COL["ax"]]),
        "E_raceline": rmse(d),
        "mean_speed": float(np.mean(vs)),
    }
    if v_request is not None:
        out["E_V"] = rmse(vs - v_request)
    return out


def error_of(prompt: BehaviourPrompt, m: dict[str, float]) -> float:
    return m["E_V"] if prompt.metric == "E_V" else m[prompt.metric]


def load_set(name_or_path: str) -> list[BehaviourPrompt]:
    path = SETS.get(name_or_path) or Path(name_or_path)
    try:
        raw = json.loads(Path(path).read_text())
        items = raw["prompts"] if isinstance(raw, dict) else raw
        out = [BehaviourPrompt(p["behaviour"], p["metric"], float(p["reference"]), p["prompt"], p.get("paper_default_error")) for p in items]
    except FileNotFoundError:
        raise BadData(f"behaviour set '{name_or_path}' not found; use B, B' or a JSON file") from None
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as e:
        raise BadData(f"{path}: not a behaviour set ({e}); each prompt needs behaviour, metric, reference, prompt") from None
    for p in out:
        if p.behaviour not in BEHAVIOURS or METRIC_OF[p.behaviour] != p.metric:
            raise BadData(f"{path}: prompt '{p.prompt}' has behaviour {p.behaviour!r} / metric {p.metric!r}; behaviours are {BEHAVIOURS}")
    return out


def set_for_track(track_name: str) -> list[BehaviourPrompt]:
    """B' on the Grand Tour, B on Circle; other tracks get B' phrasings (track-independent metrics)."""
    return load_set(SET_FOR_TRACK.get(track_name, "B'"))



def guess_behaviour(instruction: str) -> tuple[str, float | None]:
    """The behaviour (and requested speed) an instruction most likely asks for, from its words.

    Used where no label exists (``rxr ask --drive``); evaluation sets carry their own labels.
    """
    import re

    from robotxr1_cli.errors import BadConfig

    t = instruction.lower()
    if re.search(r"revers|backward|back (the \w+ )?up|retreat", t):
        return "reverse", -1.0
    m = re.search(r"(-?\d+(?:\.\d+)?)\s*(m/s|meters? per second|metres? per second|mps)", t)
    if m:
        return "speed", float(m.group(1))
    if re.search(r"smooth|jerk|fluid|gentl|comfort|lateral acc", t):
        return "smooth", None
    if re.search(r"cent(er|re)|middle|wall|midline", t):
        return "centerline", None
    raise BadConfig(f"cannot tell which metric '{instruction}' asks for; pass --behaviour centerline|speed|reverse|smooth")
