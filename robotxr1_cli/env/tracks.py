"""Tracks: the racing line as a periodic curve over s, walls, centerline, Frenet frame.

The reference line of the Frenet frame is the raceline (as in the race
stack): ``s`` runs along it and ``n`` is the signed lateral offset, left
positive. Walls sit at ``n = d_left(s)`` and ``n = -d_right(s)``; the
centerline at ``n = (d_left - d_right) / 2``. Lookups go through dense
tables and ``np.interp`` so they are cheap inside the simulator loop.

Files are the race stack's ``global_waypoints.json`` (the project writes its
own generated tracks in the same shape, so there is one loader).
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from scipy.interpolate import CubicSpline

from robotxr1_cli.env import projection
from robotxr1_cli.errors import BadTrack, TrackNotFound
from robotxr1_cli.files import atomic_path
from robotxr1_cli.paths import rxr_home, track_search_path

WAYPOINTS_FILE = "global_waypoints.json"
SCALING_FILE = "speed_scaling.yaml"
RACELINE_KEY = "global_traj_wpnts_iqp"
CENTERLINE_KEY = "centerline_waypoints"
DENSE_STEP = 0.02  # [m] spacing of the lookup tables


def _periodic_spline(s: np.ndarray, v: np.ndarray) -> CubicSpline:
    v = np.array(v, dtype=float)
    v[-1] = v[0]
    return CubicSpline(s, v, bc_type="periodic")


@dataclass
class Track:
    """A closed track. Build with :func:`load_track` or :func:`Track.from_waypoints`."""

    name: str
    length: float
    s: np.ndarray  # dense grid over [0, length], last point == first point
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray  # unwrapped heading of the raceline
    kappa: np.ndarray
    vx: np.ndarray  # raceline speed profile [m/s]
    d_left: np.ndarray  # wall distances measured from the raceline
    d_right: np.ndarray
    center_xy: np.ndarray = field(repr=False)  # (M, 2) centerline points, as given
    centerline_length: float = 0.0
    source: str = ""
    speed_scaling: float = 1.0  # the race stack's velocity scaler: v_ref = speed_scaling * vx
    _projector: projection.Projector | None = field(default=None, init=False, repr=False, compare=False)
    _as_lists: tuple[list[float], list[float], list[float]] | None = field(default=None, init=False, repr=False,
                                                                           compare=False)

    # ----- construction -------------------------------------------------
    @classmethod
    def from_waypoints(cls, name: str, raceline: list[dict], centerline: list[dict], source: str = "") -> Track:
        """A Track from the race stack's raceline and centerline waypoints (dicts with x_m, y_m, ...).

        BadTrack when there are fewer than 10 raceline points, a key is missing, or the raceline leaves the track.
        """
        if len(raceline) < 10:
            raise BadTrack(f"track '{name}': raceline has {len(raceline)} waypoints; need at least 10")
        get = lambda key: np.array([float(w[key]) for w in raceline])  # noqa: E731
        try:
            xs, ys, dl, dr, vx = get("x_m"), get("y_m"), get("d_left"), get("d_right"), get("vx_mps")
        except KeyError as e:
            raise BadTrack(f"track '{name}': raceline waypoints lack the key {e}; expected the race stack's fields") from None
        if np.hypot(xs[0] - xs[-1], ys[0] - ys[-1]) > 1e-6:  # close the loop
            xs, ys, dl, dr, vx = (np.append(a, a[0]) for a in (xs, ys, dl, dr, vx))
        seg = np.hypot(np.diff(xs), np.diff(ys))
        keep = np.concatenate([[True], seg > 1e-9])
        xs, ys, dl, dr, vx = (a[keep] for a in (xs, ys, dl, dr, vx))
        s_knots = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xs), np.diff(ys)))])
        length = float(s_knots[-1])
        sx, sy = _periodic_spline(s_knots, xs), _periodic_spline(s_knots, ys)
        n = max(int(np.ceil(length / DENSE_STEP)), 50)
        s = np.linspace(0.0, length, n + 1)
        dx, dy = sx(s, 1), sy(s, 1)
        ddx, ddy = sx(s, 2), sy(s, 2)
        psi = np.unwrap(np.arctan2(dy, dx))
        kappa = (dx * ddy - dy * ddx) / np.maximum((dx**2 + dy**2) ** 1.5, 1e-12)
        lin = lambda v: np.interp(s, s_knots, v)  # noqa: E731
        cxy = np.array([[float(w["x_m"]), float(w["y_m"])] for w in centerline]) if centerline else np.zeros((0, 2))
        if len(cxy) > 1 and np.hypot(*(cxy[0] - cxy[-1])) > 1e-6:
            clen = float(np.sum(np.hypot(*np.diff(np.vstack([cxy, cxy[:1]]), axis=0).T)))
        elif len(cxy) > 1:
            clen = float(np.sum(np.hypot(*np.diff(cxy, axis=0).T)))
        else:
            clen = 0.0
        track = cls(name, length, s, sx(s), sy(s), psi, kappa, lin(vx), lin(dl), lin(dr), cxy, clen, source)
        if np.any(track.d_left <= 0) or np.any(track.d_right <= 0):
            raise BadTrack(f"track '{name}': the raceline leaves the track (a wall distance <= 0)")
        return track

    # ----- lookups over s (periodic) ------------------------------------
    def wrap(self, s):
        """``s`` (m) wrapped into [0, length)."""
        return np.mod(s, self.length)

    def _at(self, table: np.ndarray, s):
        return np.interp(np.mod(s, self.length), self.s, table)

    def kappa_at(self, s):
        return self._at(self.kappa, s)

    def vx_at(self, s):
        return self._at(self.vx, s)

    def vref_at(self, s):
        """The MPC's reference speed: the raceline's speed profile times the track's speed scaling."""
        return self.speed_scaling * self._at(self.vx, s)

    def mpc_lookup(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(curvature, reference speed, left and right wall distance) at each s: the four lookups the MPC makes per
        solve, with s wrapped once (the same numbers as ``kappa_at``, ``vref_at``, ``d_left_at``, ``d_right_at``)."""
        sm = np.mod(s, self.length)
        return (np.interp(sm, self.s, self.kappa), self.speed_scaling * np.interp(sm, self.s, self.vx),
                np.interp(sm, self.s, self.d_left), np.interp(sm, self.s, self.d_right))

    def d_left_at(self, s):
        return self._at(self.d_left, s)

    def d_right_at(self, s):
        return self._at(self.d_right, s)

    def psi_at(self, s):
        return self._at(self.psi, s)

    def center_offset_at(self, s):
        """Lateral position n of the centerline at s."""
        return 0.5 * (self._at(self.d_left, s) - self._at(self.d_right, s))

    def wall_distances(self, s, n):
        """(distance to the left wall, distance to the right wall) of a point (s, n)."""
        return self.d_left_at(s) - n, self.d_right_at(s) + n

    def centerline_distance(self, s, n):
        """Signed lateral distance of (s, n) from the centerline (left positive)."""
        return n - self.center_offset_at(s)

    # ----- Frenet <-> Cartesian ------------------------------------------
    def frenet_to_cartesian(self, s, n):
        """The (x, y) of the Frenet point (s, n): ``n`` metres left of the raceline at ``s``."""
        psi = self.psi_at(s)
        return self._at(self.x, s) - n * np.sin(psi), self._at(self.y, s) + n * np.cos(psi)

    def cartesian_to_frenet(self, x, y, s_guess=None, window: float = 3.0):
        """Project points onto the raceline; returns (s, n).

        With ``s_guess`` only the table within ``window`` metres of it is
        searched (the simulator's case: cheap and never jumps across a
        narrow part of the map).
        """
        x0 = x
        x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
        m = len(self.s) - 1  # the last grid point duplicates the first
        if s_guess is not None and np.ndim(s_guess) == 0 and len(x) > 1 and len(x) == len(y) and projection.available():
            # the simulator's case, in C (env/projection.py): the same numbers as below, to the last bit
            if self._projector is None:
                self._projector = projection.Projector(self.s, self.x, self.y, self.length)
            return self._projector(x, y, float(s_guess), int(window / (self.length / m)) + 1)
        if s_guess is None:
            idx = np.arange(m)
            cand = np.broadcast_to(idx, (len(x), m))
        else:
            k0 = np.round(np.mod(np.atleast_1d(s_guess), self.length) / self.length * m).astype(int)
            w = int(window / (self.length / m)) + 1
            if len(k0) == 1 and len(x) > 1:
                k0 = np.broadcast_to(k0, x.shape)  # one guess for every point
            lo = int(k0[0]) - w if len(k0) else -1
            if 0 <= lo and lo + 2 * w < m and np.all(k0 == k0[0]):
                # one window for every point, not wrapping: the same candidates in the same order, read as views
                # (the simulator's case, a period's points around one guess); the same nearest points to the bit
                xw, yw = self.x[lo:lo + 2 * w + 1], self.y[lo:lo + 2 * w + 1]
                d2 = (xw[None, :] - x[:, None]) ** 2 + (yw[None, :] - y[:, None]) ** 2
                return self._refine(x, y, lo + np.argmin(d2, axis=1), m, x0)
            cand = np.mod(k0[:, None] + np.arange(-w, w + 1)[None, :], m)
        d2 = (self.x[cand] - x[:, None]) ** 2 + (self.y[cand] - y[:, None]) ** 2
        return self._refine(x, y, cand[np.arange(len(x)), np.argmin(d2, axis=1)], m, x0)

    def _refine(self, x: np.ndarray, y: np.ndarray, k: np.ndarray, m: int, x0):
        """(s, n) of each point, projected on the raceline segments before and after its nearest table point k.

        A point takes the segment after k only where it is strictly nearer than the one before. Plain floats, point
        by point: for the few points of a simulator step this is several times faster than numpy on tiny arrays,
        and the same IEEE operations give the same numbers.
        """
        tx_, ty_, ts_ = self._lists()
        s_out, n_out = np.full(len(x), np.nan), np.full(len(x), np.nan)  # NaN where no segment is nearer (NaN input)
        for i, (xi, yi, ki) in enumerate(zip(x.tolist(), y.tolist(), k.tolist())):
            best = math.inf
            for a in ((ki - 1) % m, ki):
                px, py = tx_[a], ty_[a]
                dx, dy = tx_[a + 1] - px, ty_[a + 1] - py
                seg2 = dx * dx + dy * dy
                if seg2 <= 0.0:  # a repeated table point: no segment to project on
                    continue
                t = min(max(((xi - px) * dx + (yi - py) * dy) / seg2, 0.0), 1.0)
                ex, ey = xi - (px + t * dx), yi - (py + t * dy)
                d2 = ex * ex + ey * ey
                if d2 < best:
                    best = d2
                    s_out[i] = ts_[a] + t * (ts_[a + 1] - ts_[a])
                    n_out[i] = (dx * ey - dy * ex) / math.sqrt(seg2)
        s_out = np.mod(s_out, self.length)
        return (s_out, n_out) if len(x) > 1 or np.ndim(x0) else (float(s_out[0]), float(n_out[0]))

    def _lists(self) -> tuple[list[float], list[float], list[float]]:
        """The raceline table's x, y and s as Python lists, made once (scalar reads from numpy are slow)."""
        if self._as_lists is None:
            self._as_lists = (self.x.tolist(), self.y.tolist(), self.s.tolist())
        return self._as_lists

    def straight_start(self, span: float = 3.0) -> float:
        """s at the start of the straightest ``span`` metres: where rollouts begin."""
        k = np.abs(self.kappa[:-1])
        w = max(int(span / (self.length / len(k))), 1)
        mean = np.convolve(np.concatenate([k, k[:w]]), np.ones(w) / w, mode="valid")[: len(k)]
        return float(self.s[int(np.argmin(mean))])

    # ----- geometry for plots and metrics ----------------------------------
    def walls_xy(self) -> tuple[np.ndarray, np.ndarray]:
        """The left and right walls as (x, y) rows over the dense s grid."""
        lx, ly = self.frenet_to_cartesian(self.s, self.d_left)
        rx, ry = self.frenet_to_cartesian(self.s, -self.d_right)
        return np.column_stack([lx, ly]), np.column_stack([rx, ry])

    def centerline_xy(self) -> np.ndarray:
        """The centerline as (x, y) rows over the dense s grid."""
        cx, cy = self.frenet_to_cartesian(self.s, self.center_offset_at(self.s))
        return np.column_stack([cx, cy])

    def summary(self) -> dict:
        """The track's lengths and widths (m), raceline speed range (m/s), peak |curvature| (1/m), scaling, source."""
        width = self.d_left + self.d_right
        return {
            "name": self.name,
            "raceline_m": round(self.length, 2),
            "centerline_m": round(self.centerline_length, 2),
            "width_min_m": round(float(width.min()), 2),
            "width_max_m": round(float(width.max()), 2),
            "v_min_mps": round(float(self.vx.min()), 2),
            "v_max_mps": round(float(self.vx.max()), 2),
            "kappa_max": round(float(np.abs(self.kappa).max()), 3),
            "speed_scaling": self.speed_scaling,
            "source": self.source,
        }


# ----- files ------------------------------------------------------------

def read_waypoints_file(path: Path, name: str | None = None, read_scaling: bool = True) -> Track:
    """The Track in a race stack global_waypoints.json, with the speed_scaling.yaml beside it (if any).

    Its name defaults to the folder's for a global_waypoints.json, else the file's stem; TrackNotFound or BadTrack.
    """
    path = Path(path)
    name = name or (path.parent.name if path.name == WAYPOINTS_FILE else path.stem)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise TrackNotFound(f"no track file at {path}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BadTrack(f"{path} is not valid JSON ({e}); expected the race stack's global_waypoints.json") from None
    try:
        raceline = data[RACELINE_KEY]["wpnts"]
        centerline = data.get(CENTERLINE_KEY, {}).get("wpnts", [])
    except (KeyError, TypeError, AttributeError):
        raise BadTrack(
            f"{path} has no '{RACELINE_KEY}.wpnts'; expected the race stack's global_waypoints.json"
        ) from None
    track = Track.from_waypoints(name, raceline, centerline, source=str(path))
    if read_scaling:
        track.speed_scaling = read_speed_scaling(path.parent / SCALING_FILE)
    return track


RACE_STACK_DEFAULT_SCALING = 0.5  # what the race stack's maps run at without a tuned scaling (global_limit 0.5)


def read_speed_scaling(path: Path) -> float:
    """The velocity scaling of a track's speed_scaling.yaml (1.0 when there is none); see ``parse_speed_scaling``."""
    if not path.is_file():
        return 1.0
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError:
        raise BadTrack(f"{path} is not valid YAML; expected 'speed_scaling: NUMBER' or the race stack's sectors") from None
    return parse_speed_scaling(raw, str(path))[0]


def parse_speed_scaling(raw, where: str) -> tuple[float, str]:
    """(scaling, how it was read) from rxr's ``speed_scaling: X`` or the race stack's sector file.

    The race stack's file (``global_limit`` or ``global_scaling``, ``n_sectors``, ``SectorK: {start, end,
    scaling}``) scales each sector's raceline speed; rxr drives one scaling per track, so sectors that
    differ give their lowest (the car can drive every sector at it), and the message says so.
    """
    if not isinstance(raw, dict):
        raise BadTrack(f"{where}: expected 'speed_scaling: NUMBER' or the race stack's sectors")
    try:
        if "speed_scaling" in raw:
            v, how = float(raw["speed_scaling"]), "speed_scaling"
        else:
            sectors = [v for k, v in raw.items() if str(k).startswith("Sector") and isinstance(v, dict)]
            scalings = sorted({float(s["scaling"]) for s in sectors})
            if not scalings:
                raise KeyError("Sector0")
            v = scalings[0]
            how = (f"the race stack's sector scaling {v:g}" if len(scalings) == 1 else
                   f"the lowest of the race stack's sector scalings {', '.join(f'{x:g}' for x in scalings)}")
            limit = raw.get("global_limit")
            if limit is not None and float(limit) < v:  # the race stack's scaler clips every sector to it
                v, how = float(limit), how + f", clipped to its global_limit {float(limit):g}"
    except (KeyError, TypeError, ValueError):
        raise BadTrack(f"{where}: expected 'speed_scaling: NUMBER' or the race stack's 'SectorK: {{scaling: X}}'") from None
    if not 0 < v <= 2:
        raise BadTrack(f"{where}: speed scaling {v} is outside (0, 2]")
    return v, how


def user_tracks_dir() -> Path:
    """The folder imported tracks go to: ``tracks/`` in the rxr home."""
    return rxr_home() / "tracks"


def _search(extra=None) -> list[Path]:
    path = track_search_path(extra)
    path.insert(len(extra or []), user_tracks_dir())
    return path


def find_track_file(name: str, extra=None) -> Path:
    """The waypoints file of a named track (first match on the search path), or a JSON path given as the name.

    TrackNotFound names the known tracks and how to import or generate one.
    """
    if name.endswith(".json") and Path(name).is_file():
        return Path(name)
    for folder in _search(extra):
        f = folder / name / WAYPOINTS_FILE
        if f.is_file():
            return f
    known = ", ".join(sorted(list_tracks(extra))) or "none"
    raise TrackNotFound(
        f"track '{name}' not found (known: {known}); import it with "
        f"`rxr tracks import path/to/global_waypoints.json --name {name}`, "
        f"generate one with `rxr tracks generate [--family mixed]`, or point RXR_TRACK_PATH at a folder of tracks"
    )


_CACHE: dict[tuple, Track] = {}


def load_track(name: str, extra=None) -> Track:
    """The named track (or JSON file), read once and cached until its file changes."""
    f = find_track_file(name, extra)
    key = (str(f.resolve()), f.stat().st_mtime)
    if key not in _CACHE:
        _CACHE[key] = read_waypoints_file(f, name if not name.endswith(".json") else None)
    return _CACHE[key]


def list_tracks(extra=None) -> dict[str, Path]:
    """Every track on the search path: name -> its waypoints file (the first folder holding a name wins)."""
    found: dict[str, Path] = {}
    for folder in _search(extra):
        if folder.is_dir():
            for f in sorted(folder.glob(f"*/{WAYPOINTS_FILE}")):
                found.setdefault(f.parent.name, f)
    return found


def import_track(src: Path, name: str, dest_root: Path | None = None,
                 scaling_file: Path | None = None) -> tuple[Path, str]:
    """Validate ``src`` and copy it as track ``name`` (default under the user's folder), with its speed scaling.

    The scaling comes from ``scaling_file``, else the speed_scaling.yaml beside ``src`` (rxr's or the race
    stack's format), else the race stack's default 0.5; it is written in rxr's format beside the copy.
    Returns the new waypoints file and a sentence saying which scaling the track drives at and why.
    """
    src = Path(src)
    read_waypoints_file(src, name, read_scaling=False)  # validates the waypoints before copying
    given = Path(scaling_file) if scaling_file else src.parent / SCALING_FILE
    if scaling_file and not given.is_file():
        raise BadTrack(f"speed scaling file {given} not found")
    if given.is_file():
        try:
            raw = yaml.safe_load(given.read_text()) or {}
        except yaml.YAMLError:
            raise BadTrack(f"{given} is not valid YAML") from None
        scaling, how = parse_speed_scaling(raw, str(given))
        why = f"{how} from {given}"
    else:
        scaling, why = RACE_STACK_DEFAULT_SCALING, (f"no {SCALING_FILE} beside {src.name}: the race stack's default "
                                                     f"{RACE_STACK_DEFAULT_SCALING:g}; pass --speed-scaling FILE to set it")
    dest = (dest_root or user_tracks_dir()) / name
    with atomic_path(dest / WAYPOINTS_FILE) as tmp:
        shutil.copyfile(src, tmp)
    with atomic_path(dest / SCALING_FILE) as tmp:
        tmp.write_text(f"# imported by rxr tracks import: {why}\nspeed_scaling: {scaling:g}\n")
    return dest / WAYPOINTS_FILE, f"drives at speed scaling {scaling:g} ({why})"
