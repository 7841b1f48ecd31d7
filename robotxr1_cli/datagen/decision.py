"""The decision role's windows of driving: eight styles driven in the simulator.

A window is a short state history at 10 Hz (s, d, s_speed, d_speed,
d_left, d_right per sample, plus reversing and crashed flags), labelled by
the rules in ``datagen.labels``.

Windows are cut from driving in the simulator in eight styles. Most styles
are MPC parameter sets; where parameters cannot produce a style (hugging
the left wall, holding the centerline exactly, weaving), a lateral
reference controller follows an offset line instead.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Callable

import numpy as np

from robotxr1_cli.datagen.labels import RATE_HZ, STYLES, balance, labels, make_window, window_sample
from robotxr1_cli.env.rollout import drive, make_mpc, start_mpc
from robotxr1_cli.env.sim.simulator import COL, SAMPLE_HZ, SimConfig, Simulator
from robotxr1_cli.env.tracks import load_track

# ----------------------------------------------------------------------- driving


def _on_raceline(track, s: float, t: float) -> float:
    return 0.0


@dataclass
class Style:
    """A driving style: MPC parameters or a reference controller's lateral target (m), and a settling time (s)."""

    name: str
    params: dict | None = None  # MPC parameters, or None for the lateral reference controller
    n_ref: Callable[..., float] = _on_raceline  # (track, s, t) -> lateral target relative to the raceline
    speed: float = 2.0  # reference controller's speed
    settle_s: float = 4.0


def _styles() -> dict[str, Style]:
    return {
        "raceline": Style("raceline", {"qn": 60.0, "qalpha": 20.0, "v_max": 3.0}),
        "reversing": Style("reversing", {"v_min": -2.0, "v_max": -1.0}),
        "stopped": Style("stopped", {"v_min": 0.0, "v_max": 0.0, "a_min": -5.0}, settle_s=6.0),
        "fast": Style("fast", {"v_min": 3.5, "v_max": 4.5}),
        "slow_forward": Style("slow_forward", {"v_min": 0.4, "v_max": 1.0}),
        "centerline": Style("centerline", n_ref=lambda tr, s, t: float(tr.center_offset_at(s)), speed=1.2),
        "left_wall": Style("left_wall", n_ref=lambda tr, s, t: float(tr.d_left_at(s)) - 0.3, speed=1.5),
        # weave about the racing line (0.5 m, 1.1 s period), kept 0.3 m off the walls
        "oscillating": Style("oscillating", n_ref=lambda tr, s, t: float(np.clip(
            0.5 * math.sin(2 * math.pi * t / 1.1), -(tr.d_right_at(s) - 0.3), tr.d_left_at(s) - 0.3)), speed=2.5),
    }


def _reference_drive(sim, track, style: Style, seconds: float) -> np.ndarray:
    """Follow n_ref with a Frenet steering law: curvature feed-forward + offset and heading feedback."""
    L = sim.vp.wheelbase
    dmax = sim.vp.steer_max
    steps = int(round(seconds * sim.cfg.control_hz))
    for k in range(steps):
        s, n, alpha, v, _ = sim.frenet_state()
        t = k / sim.cfg.control_hz
        look = max(v, 0.5) * 0.3
        target = style.n_ref(track, s + look, t)
        kappa = float(track.kappa_at(s))
        alpha_des = math.atan2(1.8 * (target - n), max(abs(v), 0.5) * 0.6)
        delta = math.atan(L * kappa) + 1.2 * (alpha_des - alpha)
        delta = max(-dmax, min(dmax, delta))
        if not sim.step(style.speed, delta, 0.0, record=True):
            break
    return sim.trace()


def drive_style(track, style: Style, seconds: float, start_s: float, seed: int = 0) -> np.ndarray:
    """50 Hz trace of ``seconds`` of driving in one style, after its settling time."""
    sim = Simulator(track, SimConfig(seed=seed))
    v0 = float(np.clip(track.vx_at(start_s), 1.0, 3.0))
    if style.params is None:
        sim.reset(s=start_s, n=style.n_ref(track, start_s, 0.0) * 0.5, v=min(v0, style.speed))
        tr = _reference_drive(sim, track, style, style.settle_s + seconds)
    else:
        sim.reset(s=start_s, v=v0)
        mpc = make_mpc(track, sim.vp)
        start_mpc(mpc, sim.frenet_state(), style.params)
        drive(sim, mpc, int(round((style.settle_s + seconds) * sim.cfg.control_hz)))
        tr = sim.trace()
    t = tr[:, COL["t"]]
    return tr[t >= t[0] + style.settle_s] if len(tr) else tr


MIN_LEN = {"oscillating": 12}  # two sign changes of d need about one weaving period (1.1 s)
# Tracks a style is driven on. The Grand Tour's racing line runs within 0.4 m of a wall over much of the lap,
# so weaving about it reaches |d| >= 0.3 on both sides in only ~60-80 % of windows; Circle allows it (97 %).
STYLE_TRACKS = {"oscillating": ("circle", "oval")}


def windows_from_trace(trace: np.ndarray, track, n: int, rng: random.Random, style: str, min_len: int = 3,
                       max_len: int = 12) -> list[dict]:
    """``n`` labelled windows of ``min_len``..``max_len`` samples at random spots of a 50 Hz trace thinned to 10 Hz.

    A window counts as crashed if the first collision comes before its end; too short a trace gives none.
    """
    step = int(round(SAMPLE_HZ / RATE_HZ))
    tr = trace[::step]
    if len(tr) < max_len + 1:
        return []
    s, d = tr[:, COL["s"]], tr[:, COL["d"]]
    dl, dr = track.wall_distances(s, d)
    crashed_at = np.nonzero(tr[:, COL["collision"]] > 0)[0]
    min_len = max(min_len, MIN_LEN.get(style, 0))
    out = []
    for _ in range(n):
        ln = rng.randint(min_len, max_len)
        a = rng.randrange(0, len(tr) - ln)
        rows = [window_sample(s=s[i], d=d[i], s_speed=tr[i, COL["s_speed"]], d_speed=tr[i, COL["d_speed"]],
                              d_left=dl[i], d_right=dr[i]) for i in range(a, a + ln)]
        w = make_window(rows, crashed=bool(len(crashed_at) and crashed_at[0] < a + ln), style=style)
        w["labels"] = labels(w)
        out.append(w)
    return out


def generate_decision_dataset(tracks: list[str], train_per_style: int = 100, test_per_style: int = 25, seed: int = 0,
                              seconds: float = 20.0, progress=None) -> dict:
    """Windows of all eight styles: {'train': [...], 'test': [...], 'card': {...}}.

    Train and test windows come from different drives (different start points on the lap), so no test window
    overlaps a training one.
    """
    rng = random.Random(seed)
    styles = _styles()
    plan = []
    for st in STYLES:
        tks = [t for t in tracks if t in STYLE_TRACKS.get(st, tracks)] or list(tracks)
        plan += [(st, t) for t in tks]
    out: dict = {"train": [], "test": []}
    for i, (st, tname) in enumerate(plan):
        tr = load_track(tname)
        n_tracks = sum(1 for s_, _ in plan if s_ == st)
        L = float(tr.length)
        for split, per, offset in (("train", train_per_style, 0.0), ("test", test_per_style, 0.5)):
            k = per // n_tracks + (1 if [t for s_, t in plan if s_ == st].index(tname) < per % n_tracks else 0)
            if k == 0:  # nothing to cut from this split: no drive (no random draw is skipped either)
                continue
            ws = []
            for attempt in range(6):  # a drive that ends at a wall early is retried from further along the lap
                start = (tr.straight_start() + (offset + 0.13 * attempt) * L) % L
                trace = drive_style(tr, styles[st], seconds, start, seed=seed)
                if len(trace) >= int(0.9 * seconds * 50):
                    ws = windows_from_trace(trace, tr, k, rng, st)
                    break
            for j, w in enumerate(ws):
                w["id"] = f"{split}-{st}-{tname}-{j:03d}"
                w["track"] = tname
                w["split"] = split
            out[split] += ws
        if progress:
            progress(i + 1, len(plan))
    out["card"] = {"seed": seed, "tracks": list(tracks), "rate_hz": RATE_HZ, "window_samples": [3, 12],
                   "train_windows": len(out["train"]), "test_windows": len(out["test"]),
                   "styles": {st: {"params": styles[st].params, "reference_controller": styles[st].params is None,
                                   "tracks": [t for s_, t in plan if s_ == st]} for st in STYLES},
                   "balance": {sp: balance(out[sp]) for sp in ("train", "test")}}
    return out
