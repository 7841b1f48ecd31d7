"""Families of generated training tracks: closed circuits drawn from a seed, never built from the Grand Tour.

A track is a simple polygon whose corners are rounded with arcs (fillets):
the polygon's edges become straights, its corners become turns of the
fillet's radius, and a reflex corner (the polygon bends inwards) turns the
other way, which gives chicanes. The corners sit on a stretched, jittered
ring around the origin (star-shaped, so the polygon never crosses itself);
a long stretch makes long straights into hairpins. A draw is kept only
when every fillet fits its edges, the walls keep ``clearance`` from each
other everywhere, the tightest turn leaves the inner wall a real radius,
and the lap length is in range; otherwise the next draw from the same
random stream is tried, so a (family, index) pair always gives the same
track. The raceline and speeds come from ``trackgen.waypoints_of``.

Track ``NAME-i`` of a family is drawn from ``numpy.random.default_rng([FAMILY_SEED[NAME], i])``.
``family:NAME:K[:START]`` names tracks START .. START+K-1 (``expand``), and
``ensure`` writes any that are missing into the user's tracks folder.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from robotxr1_cli.env.trackgen import OvalSpec, waypoints_of, write_generated
from robotxr1_cli.env.tracks import WAYPOINTS_FILE, find_track_file, user_tracks_dir
from robotxr1_cli.errors import BadConfig, TrackNotFound


@dataclass(frozen=True)
class FamilySpec:
    """What a family draws from: corner count, ring size and stretch, jitter, fillet radii, widths, lap length."""

    corners: tuple[int, int]  # polygon corners, inclusive range
    size: tuple[float, float]  # [m] ring radius
    stretch: tuple[float, float]  # x/y aspect of the ring (long straights into hairpins)
    jitter: float  # radial jitter of the corners, a fraction of the ring radius (reflex corners: chicanes)
    fillet: tuple[float, float]  # [m] centerline radius of the turns
    width: tuple[float, float]  # [m] track width
    length: tuple[float, float] = (30.0, 90.0)  # [m] centerline lap length
    clearance: float = 0.6  # [m] least gap between walls that are not neighbours along the track
    v_top: float = 7.0  # [m/s] the speed profile's cap
    a_lat: float = 5.0  # [m/s^2] what the NUC2 holds through a long turn (at 7 it runs wide on sweepers)


FAMILIES: dict[str, FamilySpec] = {
    # long straights into tight turns, narrow to medium
    "hairpins": FamilySpec(corners=(4, 6), size=(6.0, 9.0), stretch=(1.8, 2.8), jitter=0.15, fillet=(1.3, 2.2),
                           width=(1.8, 2.6)),
    # many corners with deep dents: quick left-right sequences
    "chicanes": FamilySpec(corners=(7, 10), size=(6.0, 9.0), stretch=(1.0, 1.6), jitter=0.45, fillet=(1.4, 2.6),
                           width=(1.8, 3.0)),
    # few corners, big radii, wide
    "sweepers": FamilySpec(corners=(5, 7), size=(7.0, 10.0), stretch=(1.0, 1.5), jitter=0.2, fillet=(3.0, 5.5),
                           width=(2.5, 3.5)),
    # all of the above: each track draws its own shape from between them
    "mixed": FamilySpec(corners=(4, 9), size=(6.0, 9.5), stretch=(1.0, 2.6), jitter=0.35, fillet=(1.3, 4.5),
                        width=(1.8, 3.5)),
}
FAMILY_SEED = {"hairpins": 11, "chicanes": 12, "sweepers": 13, "mixed": 14}
STEP = 0.1  # [m] centerline spacing
_NAME = re.compile(r"^(?P<family>[a-z]+)-(?P<index>\d+)$")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def filleted_centerline(corners: np.ndarray, radii: np.ndarray, step: float = STEP) -> np.ndarray | None:
    """The closed centerline of a polygon (counter-clockwise corners) with each corner rounded by its radius.

    Returns evenly spaced points (M, 2), or None when a fillet does not fit beside its neighbours on an edge.
    """
    n = len(corners)
    u_in = np.array([_unit(corners[i] - corners[i - 1]) for i in range(n)])
    u_out = np.roll(u_in, -1, axis=0)
    turn = np.array([np.arctan2(_cross(u_in[i], u_out[i]), float(u_in[i] @ u_out[i])) for i in range(n)])
    if np.any(np.abs(turn) > np.radians(150)):
        return None  # a turn this sharp needs an impossible fillet; hairpins come from two corners in a row
    tangent = radii * np.tan(np.abs(turn) / 2)
    edges = np.linalg.norm(np.roll(corners, -1, axis=0) - corners, axis=1)  # edge i: corner i -> i + 1
    if np.any(tangent + np.roll(tangent, -1) > 0.9 * edges):
        return None
    pieces = []
    for i in range(n):
        a = corners[i] - tangent[i] * u_in[i]  # the arc's start on the incoming edge
        side = np.sign(turn[i]) or 1.0
        normal = side * np.array([-u_in[i][1], u_in[i][0]])
        centre = a + radii[i] * normal
        a0 = np.arctan2(*(a - centre)[::-1])
        k = max(2, int(np.ceil(radii[i] * abs(turn[i]) / (step / 4))))
        ang = a0 + side * np.linspace(0.0, abs(turn[i]), k)
        pieces.append(centre + radii[i] * np.column_stack([np.cos(ang), np.sin(ang)]))
        b = corners[i] + tangent[i] * u_out[i]  # the arc's end, then the straight to the next corner's arc
        nxt = corners[(i + 1) % n] - tangent[(i + 1) % n] * u_out[i]
        k = max(2, int(np.ceil(np.linalg.norm(nxt - b) / (step / 4))))
        pieces.append(b + np.linspace(0.0, 1.0, k)[1:-1, None] * (nxt - b))
    dense = np.vstack(pieces)
    return _resample(dense, step)


def _resample(p: np.ndarray, step: float) -> np.ndarray:
    """A closed polyline resampled to even spacing of about ``step``."""
    closed = np.vstack([p, p[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    m = int(round(s[-1] / step))
    t = np.linspace(0.0, s[-1], m, endpoint=False)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def walls_clear(center: np.ndarray, width: float, clearance: float, step: float = STEP) -> bool:
    """True when no two centerline points farther apart along the lap than the track's own turns allow come
    closer than ``width + clearance`` (the walls would touch or cross)."""
    m = len(center)
    d = np.linalg.norm(center[:, None, :] - center[None, :, :], axis=2)
    idx = np.arange(m)
    along = np.abs(idx[:, None] - idx[None, :])
    along = np.minimum(along, m - along) * step
    near = along < (width + clearance) * np.pi / 2 + 1.0  # neighbours along the track, round its tightest turn
    return bool(np.all(d[~near] >= width + clearance))


def draw(spec: FamilySpec, rng: np.random.Generator, tries: int = 500) -> tuple[np.ndarray, float, dict]:
    """One track of a family from ``rng``: (centerline, width, the draw's numbers); BadConfig after ``tries``."""
    for _ in range(tries):
        n = int(rng.integers(spec.corners[0], spec.corners[1] + 1))
        size, stretch = rng.uniform(*spec.size), rng.uniform(*spec.stretch)
        width = float(rng.uniform(*spec.width))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * np.pi]))
        if gaps.min() < 0.5 * 2 * np.pi / n:
            continue  # corners bunched together
        r = size * (1 - spec.jitter * rng.uniform(0, 1, n))
        corners = np.column_stack([stretch ** 0.5 * r * np.cos(ang), r * np.sin(ang) / stretch ** 0.5])
        lo = max(spec.fillet[0], width / 2 + 0.3)  # the inner wall keeps a radius of at least 0.3 m
        if lo > spec.fillet[1]:
            continue
        radii = rng.uniform(lo, spec.fillet[1], n)
        center = filleted_centerline(corners, radii)
        if center is None:
            continue
        length = len(center) * STEP
        if not spec.length[0] <= length <= spec.length[1] or not walls_clear(center, width, spec.clearance):
            continue
        return center, width, {"corners": n, "size": round(size, 3), "stretch": round(stretch, 3),
                               "width": round(width, 3), "length": round(length, 2),
                               "fillet_min": round(float(radii.min()), 3)}
    raise BadConfig(f"no valid track in {tries} draws; widen the family's ranges")


def track_name(family: str, index: int) -> str:
    return f"{family}-{index}"


def parse_name(name: str) -> tuple[str, int] | None:
    """``"mixed-3"`` -> ("mixed", 3) when it names a generated family's track, else None."""
    m = _NAME.match(name)
    if m and m["family"] in FAMILIES:
        return m["family"], int(m["index"])
    return None


GENERATOR = "rxr family v1"  # bump when a change to the drawing or the raceline changes the tracks


def _drawn(family: str, index: int) -> tuple[np.ndarray, float, dict]:
    if family not in FAMILIES:
        raise BadConfig(f"unknown track family '{family}'; use one of {', '.join(FAMILIES)}")
    spec = FAMILIES[family]
    center, width, drawn = draw(spec, np.random.default_rng([FAMILY_SEED[family], index]))
    info = {"generator": GENERATOR, "family": family, "index": index, "spec": asdict(spec), "drawn": drawn}
    return center, width, info


def generate(family: str, index: int) -> dict:
    """The global_waypoints.json contents of track ``index`` of ``family`` (deterministic)."""
    center, width, info = _drawn(family, index)
    spec = FAMILIES[family]
    limits = OvalSpec(width=width, v_top=spec.v_top, a_lat=spec.a_lat, radius=max(width, 1.0))
    return waypoints_of(center, width, limits, json.dumps(info))


def _is_current(path: Path, family: str, index: int) -> bool:
    """Whether a written family track is what this code draws (an older generator's file is not)."""
    try:
        info = json.loads(json.loads(path.read_text())["map_info_str"]["data"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return info == json.loads(json.dumps(_drawn(family, index)[2]))


def expand(item: str) -> tuple[str, ...]:
    """``family:NAME:K[:START]`` -> the K track names NAME-START .. NAME-(START+K-1); any other item -> (item,)."""
    if not item.startswith("family:"):
        return (item,)
    parts = item.split(":")
    try:
        family, k = parts[1], int(parts[2])
        start = int(parts[3]) if len(parts) > 3 else 0
        if len(parts) > 4 or k < 1 or start < 0:
            raise ValueError
    except (IndexError, ValueError):
        raise BadConfig(f"'{item}': expected family:NAME:K or family:NAME:K:START with K >= 1 "
                        f"(e.g. family:mixed:4)") from None
    if family not in FAMILIES:
        raise BadConfig(f"'{item}': unknown track family '{family}'; use one of {', '.join(FAMILIES)}")
    return tuple(track_name(family, start + i) for i in range(k))


def ensure(names, dest: Path | None = None) -> list[Path]:
    """Write every generated family track among ``names`` that is not on the track search path yet, or that an
    older generator wrote into the tracks folder; returns the files written. Other names are left to
    ``find_track_file`` (a family track in a folder of the user's own is theirs: it is left as it is)."""
    root = dest or user_tracks_dir()
    written = []
    for name in names:
        parsed = parse_name(name)
        if parsed is None:
            continue
        try:
            found = find_track_file(name)
            if found.resolve() != (root / name / WAYPOINTS_FILE).resolve() or _is_current(found, *parsed):
                continue
        except TrackNotFound:
            pass
        written.append(write_generated(generate(*parsed), root / name))
    return written


def write_family(family: str, count: int, start: int = 0, dest: Path | None = None, force: bool = False) -> list[Path]:
    """Write tracks START .. START+count-1 of ``family`` into ``dest`` (default: the user's tracks folder)."""
    root = dest or user_tracks_dir()
    out = []
    for name in expand(f"family:{family}:{count}:{start}"):
        f = root / name / WAYPOINTS_FILE
        if force or not f.is_file() or not _is_current(f, *parse_name(name)):  # type: ignore[misc]
            write_generated(generate(*parse_name(name)), root / name)  # type: ignore[misc]
        out.append(f)
    return out
