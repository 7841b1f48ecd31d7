"""The simulator's Frenet odometry in C (``track_project.c``): points projected onto the raceline near one guess.

``project(track, x, y, guess, w)`` gives what ``Track.cartesian_to_frenet`` gives for one scalar guess, to the
last bit (a test compares them), without numpy's per-call costs on a period's few points. ``available()`` is
False without a C compiler, with ``RXR_CODEGEN=0`` or when the build failed; the track's numpy path runs then.
"""

from __future__ import annotations

import ctypes
import os
import threading
from functools import lru_cache
from pathlib import Path

import numpy as np

_SOURCE = Path(__file__).with_name("track_project.c")


@lru_cache(maxsize=1)
def _lib() -> ctypes.CDLL | None:
    from robotxr1_cli.env.codegen import c_library  # casadi loads only where the simulator runs

    so, _ = c_library("track_project", _SOURCE)
    if so is None:
        return None
    try:
        lib = ctypes.CDLL(str(so))
    except OSError:
        return None
    ptr = ctypes.c_void_p  # addresses as plain ints
    lib.rxr_project.argtypes = [ptr, ptr, ptr, ctypes.c_long, ctypes.c_double, ptr, ptr, ctypes.c_long,
                                ctypes.c_double, ctypes.c_long, ptr, ptr]
    lib.rxr_project.restype = None
    return lib


def available() -> bool:
    """Whether the C projection runs in this process (asked each time: ``RXR_CODEGEN`` may change)."""
    return os.environ.get("RXR_CODEGEN", "1") != "0" and _lib() is not None


class Projector:
    """One track's raceline table held as C pointers, and a buffer for the points in and out at a fixed address,
    so a call copies the few points and passes only numbers (numpy's pointer objects cost more than the work).
    The buffer is each thread's own: tracks are shared, and deploy-chat's twin projects while the car drives on
    (ctypes lets go of the GIL during the call)."""

    def __init__(self, s: np.ndarray, x: np.ndarray, y: np.ndarray, length: float):
        self._t = [np.ascontiguousarray(a, dtype=np.float64) for a in (x, y, s)]
        self._p = [a.ctypes.data for a in self._t]
        self.m = len(s) - 1
        self.length = float(length)
        self._local = threading.local()

    def __reduce__(self):  # pickled as its tables: the pointers are remade where it lands
        return (Projector, (self._t[2], self._t[0], self._t[1], self.length))

    def __call__(self, x: np.ndarray, y: np.ndarray, guess: float, w: int) -> tuple[np.ndarray, np.ndarray]:
        lib = _lib()
        assert lib is not None
        n = len(x)
        loc = self._local
        io = getattr(loc, "io", None)
        if io is None or io.shape[1] != n:  # rows: x, y, s out, n out
            io = loc.io = np.empty((4, n))
            loc.ptr = [io[i].ctypes.data for i in range(4)]
        ptr = loc.ptr
        io[0] = x
        io[1] = y
        lib.rxr_project(*self._p, self.m, self.length, ptr[0], ptr[1], n, guess, w, ptr[2], ptr[3])
        return io[2].copy(), io[3].copy()
