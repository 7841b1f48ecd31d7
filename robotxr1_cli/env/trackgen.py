"""Tracks the project makes itself: an oval (stadium) from a few numbers, with a
minimum-curvature raceline and a speed profile computed here.

Raceline: lateral offsets alpha_i along the centerline normals minimise the
sum of squared second differences of the points (a discrete curvature proxy
on an evenly spaced line), within the track width less a margin; solved as a
bounded linear least-squares problem and repeated on the resampled line.
Speed: min(v_top, sqrt(a_lat / |kappa|)), then forward and backward passes
with the acceleration and braking limits (twice round, the lap is closed).
Written in the race stack's ``global_waypoints.json`` shape.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import lsq_linear

from robotxr1_cli.env.tracks import CENTERLINE_KEY, RACELINE_KEY, WAYPOINTS_FILE
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.files import atomic_path


@dataclass
class OvalSpec:
    """What an oval is made from: straights, turn radius, width, margin (m), speed limits (m/s, m/s^2), spacing."""

    straight: float = 8.0  # [m] length of each straight
    radius: float = 3.0  # [m] centerline radius of the turns
    width: float = 2.6  # [m] track width
    margin: float = 0.35  # [m] raceline keeps this far from the walls
    v_top: float = 8.0  # [m/s] speed profile cap
    a_lat: float = 7.0  # [m/s^2] lateral acceleration of the speed profile
    a_acc: float = 4.0
    a_dec: float = 5.0
    step: float = 0.1  # [m] waypoint spacing

    def __post_init__(self):
        if self.straight < 0 or self.radius <= 0 or self.width <= 0:
            raise BadConfig("oval needs straight >= 0, radius > 0 and width > 0")
        if self.width / 2 >= self.radius:
            raise BadConfig(f"oval width {self.width} m is too wide for turn radius {self.radius} m: keep width < 2 x radius")
        if 2 * self.margin >= self.width:
            raise BadConfig(f"margin {self.margin} m leaves no room on a {self.width} m wide track")


def oval_centerline(spec: OvalSpec) -> np.ndarray:
    """Counter-clockwise stadium, evenly spaced; returns (M, 2)."""
    L, R = spec.straight, spec.radius
    total = 2 * L + 2 * np.pi * R
    s = np.linspace(0.0, total, int(round(total / spec.step)), endpoint=False)
    pts = np.empty((len(s), 2))
    for i, si in enumerate(s):
        if si < L:  # bottom straight, left to right
            pts[i] = (-L / 2 + si, -R)
        elif si < L + np.pi * R:  # right turn
            a = -np.pi / 2 + (si - L) / R
            pts[i] = (L / 2 + R * np.cos(a), R * np.sin(a))
        elif si < 2 * L + np.pi * R:  # top straight, right to left
            pts[i] = (L / 2 - (si - L - np.pi * R), R)
        else:
            a = np.pi / 2 + (si - 2 * L - np.pi * R) / R
            pts[i] = (-L / 2 + R * np.cos(a), R * np.sin(a))
    return pts


def _normals(p: np.ndarray) -> np.ndarray:
    t = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return np.column_stack([-t[:, 1], t[:, 0]])  # left of travel


def min_curvature_offsets(center: np.ndarray, half_width: float, margin: float) -> np.ndarray:
    """Offsets (m, left positive) along the centerline normals that minimise the squared second differences.

    Each offset stays within ``half_width - margin`` of the centerline (bounded linear least squares).
    """
    m = len(center)
    nrm = _normals(center)
    D = np.zeros((m, m))
    idx = np.arange(m)
    D[idx, (idx - 1) % m] = 1.0
    D[idx, idx] = -2.0
    D[idx, (idx + 1) % m] = 1.0
    A = np.vstack([D * nrm[:, 0][None, :], D * nrm[:, 1][None, :]])
    b = -np.concatenate([D @ center[:, 0], D @ center[:, 1]])
    lim = half_width - margin
    return lsq_linear(A, b, bounds=(-lim, lim)).x


def _heading_curvature(p: np.ndarray):
    d1 = (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)) / 2
    d2 = np.roll(p, -1, axis=0) - 2 * p + np.roll(p, 1, axis=0)
    psi = np.arctan2(d1[:, 1], d1[:, 0])
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    return psi, kappa


def speed_profile(kappa: np.ndarray, ds: np.ndarray, spec: OvalSpec) -> np.ndarray:
    """The speed (m/s) at each raceline point from its curvature and the segment lengths ``ds`` (m).

    min(v_top, sqrt(a_lat / |kappa|)), then capped by the acceleration and braking limits, twice round the closed lap.
    """
    v = np.minimum(spec.v_top, np.sqrt(spec.a_lat / np.maximum(np.abs(kappa), 1e-6)))
    m = len(v)
    for _ in range(2):
        for i in range(1, 2 * m):  # forward: acceleration limit
            j, k = i % m, (i - 1) % m
            v[j] = min(v[j], np.sqrt(v[k] ** 2 + 2 * spec.a_acc * ds[k]))
        for i in range(2 * m, 0, -1):  # backward: braking limit
            j, k = (i - 1) % m, i % m
            v[j] = min(v[j], np.sqrt(v[k] ** 2 + 2 * spec.a_dec * ds[j]))
    return v


def generate_oval(spec: OvalSpec) -> dict:
    """The global_waypoints.json contents of an oval: its centerline and a minimum-curvature raceline with speeds."""
    return waypoints_of(oval_centerline(spec), spec.width, spec, f"rxr generated oval {json.dumps(asdict(spec))}")


def waypoints_of(center: np.ndarray, width: float, spec: OvalSpec, info: str) -> dict:
    """The global_waypoints.json contents of a closed, evenly spaced centerline of constant ``width``.

    The raceline is the minimum-curvature line within the width less ``spec.margin``; its speeds come from
    ``spec``'s limits (``speed_profile``).
    """
    half = width / 2
    alpha = min_curvature_offsets(center, half, spec.margin)
    race = center + alpha[:, None] * _normals(center)
    seg = np.linalg.norm(np.roll(race, -1, axis=0) - race, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    psi, kappa = _heading_curvature(race)
    v = speed_profile(kappa, seg, spec)
    acc = np.gradient(v) * v / np.maximum(seg, 1e-6)
    cpsi, ckappa = _heading_curvature(center)
    cseg = np.linalg.norm(np.roll(center, -1, axis=0) - center, axis=1)
    cs = np.concatenate([[0.0], np.cumsum(cseg)[:-1]])

    def wp(i, pt, s_i, dl, dr, ps, k, vx, ax):
        return {"id": i, "s_m": float(s_i), "d_m": 0.0, "x_m": float(pt[0]), "y_m": float(pt[1]),
                "d_right": float(dr), "d_left": float(dl), "psi_rad": float(ps), "kappa_radpm": float(k),
                "vx_mps": float(vx), "ax_mps2": float(ax)}

    raceline = [wp(i, race[i], s[i], half - alpha[i], half + alpha[i], psi[i], kappa[i], v[i], acc[i]) for i in range(len(race))]
    raceline.append(dict(raceline[0], id=len(race), s_m=float(s[-1] + seg[-1])))  # closed, as the race stack writes it
    centerline = [wp(i, center[i], cs[i], half, half, cpsi[i], ckappa[i], 0.0, 0.0) for i in range(len(center))]
    return {
        "map_info_str": {"data": info},
        CENTERLINE_KEY: {"wpnts": centerline},
        RACELINE_KEY: {"wpnts": raceline},
    }


def write_generated(data: dict, out_dir: Path) -> Path:
    """Write generated track data as global_waypoints.json in ``out_dir``, atomically; returns the file's path."""
    out = Path(out_dir) / WAYPOINTS_FILE
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(data))
    return out
