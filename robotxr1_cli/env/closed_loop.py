"""The closed loop driven in C (``closed_loop.c``): MPC solve and simulator step for many periods per call.

``ClosedLoop.of(sim, mpc)`` gives the loop for a simulator and its MPC, or None where the Python loop must
run: ``RXR_CODEGEN=0``, no compiled ``qp_data`` or plant, no direct HPIPM call, odometry noise (drawn by
numpy), or the C library cannot be built. ``drive`` copies the car's and the controller's state in, runs the
periods, and copies the state, the samples and the solver counters back, so the Python objects read exactly as
if they had driven themselves. The C does what the Python does, operation for operation; a test compares the
two paths' traces and metrics.
"""

from __future__ import annotations

import ctypes
import math
import weakref
from pathlib import Path
from typing import Any

import numpy as np

from robotxr1_cli.env import codegen, projection
from robotxr1_cli.env.sim.simulator import CHUNK_S, COL, SAMPLE_EVERY

_HERE = Path(__file__).parent
_SOURCE = _HERE / "closed_loop.c"
_DEPENDS = (_HERE / "hpipm_direct.c", _HERE / "track_project.c")
# why a drive ended (closed_loop.c's RUN_*)
ALL, STEP_FALSE, PRE, BRAKE, TIME, AHEAD, HI, LO = range(8)
MAX_ARGS = 16  # the C side's argument arrays for a generated function
_P, _L, _D = ctypes.c_void_p, ctypes.c_long, ctypes.c_double
NX, NU, N_STAGE, PX = 5, 4, 6, 7  # closed_loop.c's MPC state, input, stage data and plant state sizes (build checks)


class _Ctx(ctypes.Structure):
    """Mirror of closed_loop.c's rxr_loop, field for field (its size is checked against the C side's)."""

    _fields_ = ([(n, _P) for n in ("ts", "tx", "ty", "psi", "kappa", "vx", "dl", "dr")]
                + [("m", _L), ("proj_w", _L), ("length", _D), ("speed_scaling", _D)]
                + [(n, _L) for n in ("N", "iterations", "warmup", "lookahead")]
                + [(n, _D) for n in ("dt", "accel_ff", "margin", "v_max", "v_min", "a_min", "a_max")]
                + [(n, _P) for n in ("t", "X", "U", "Xw", "Uw")]
                + [(n, _L) for n in ("has_plan", "shifts", "solves", "failures", "brakes", "u_writes")]
                + [(n, _P) for n in ("qp_data", "qp_iw", "qp_w", "w_in", "x0", "stage", "weights", "h", "g", "a",
                                     "lba", "uba", "lbx", "ubx", "w_sol")]
                + [("nw", _L), ("na", _L), ("hp", _P), ("plant", _P), ("pl_iw", _P), ("pl_w", _P)]
                + [(n, _L) for n in ("chunks", "halt", "sample_every", "steer_d", "t_chunks", "collided", "touching",
                                     "contacts")]
                + [(n, _D) for n in ("chunk_s", "s", "n", "progress", "contact_s")]
                + [(n, _P) for n in ("x", "steer_q", "xs", "imu", "px", "py", "ps", "pn", "pe", "prog", "corners",
                                     "trace")]
                + [("trace_cap", _L), ("trace_n", _L), ("mark_prev", _L), ("solve_ms", _P), ("ms_cap", _L),
                   ("ms_n", _L), ("steps_done", _L)]
                + [(n, _D) for n in ("speed_before", "pre_p", "pre_t")]
                + [("stop_on_brake", _L)]
                + [(n, _D) for n in ("t0", "post_t", "p0", "ahead", "hi", "lo")])  # type: ignore[assignment]


_lib_cache: dict[str, Any] = {}
why_not: dict[str, str] = {}  # the last build's reason for None, for `rxr bench sim`
_loops: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # Simulator -> (MPC, its loop or None)


def _lib() -> ctypes.CDLL | None:
    """The C loop's library, built once per process (None, and ``why_not["loop"]`` says why, when it cannot be)."""
    if "lib" in _lib_cache:
        return _lib_cache["lib"]
    from robotxr1_cli.env.qp_direct import _casadi_dir, _load

    cas = _casadi_dir()
    # -Bsymbolic: the HPIPM helpers it includes bind to its own copies, never to hpipm_direct's library
    so, why = codegen.c_library("closed_loop", _SOURCE, cas / "include", cas, ("hpipm", "blasfeo"),
                                cflags=("-O2", "-ffp-contract=off", "-fPIC", "-shared", "-Wl,-Bsymbolic"),
                                depends=_DEPENDS)
    lib = None
    if so is None:
        why_not["loop"] = why.replace("vm", "python", 1)
    else:
        try:
            lib = _load(so)
            lib.rxr_loop_size.restype = ctypes.c_long
            lib.rxr_drive.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long]
            lib.rxr_drive.restype = ctypes.c_int
            if lib.rxr_loop_size() != ctypes.sizeof(_Ctx):
                why_not["loop"] = "python (the C loop's context does not match its mirror)"
                lib = None
        except (OSError, AttributeError) as e:
            why_not["loop"] = f"python ({type(e).__name__}: {str(e)[:80]})"
            lib = None
    _lib_cache["lib"] = lib
    return lib


def _f64(n: int) -> np.ndarray:
    return np.zeros(max(n, 1))


class ClosedLoop:
    """One simulator and its MPC driven in C. Holds every buffer the C side reads and writes."""

    def __init__(self, lib: ctypes.CDLL, sim, mpc, qp_entry: tuple[int, list[int]], plant_entry: tuple[int, list[int]]):
        # weak: the loop is kept with its simulator (a weak-keyed table), and must not keep it alive
        self._lib, self._sim, self._mpc = lib, weakref.ref(sim), weakref.ref(mpc)
        c = self.ctx = _Ctx()
        keep: list[np.ndarray] = []
        self._keep = keep

        def ptr(a: np.ndarray) -> int:
            keep.append(a)
            return a.ctypes.data

        tr = sim.track
        tables = [np.ascontiguousarray(a, dtype=np.float64) for a in
                  (tr.s, tr.x, tr.y, tr.psi, tr.kappa, tr.vx, tr.d_left, tr.d_right)]
        for name, a in zip(("ts", "tx", "ty", "psi", "kappa", "vx", "dl", "dr"), tables, strict=True):
            setattr(c, name, ptr(a))
        c.m = len(tr.s) - 1
        c.proj_w = int(3.0 / (tr.length / c.m)) + 1  # Simulator.step's window of 3 m
        c.length, c.speed_scaling = float(tr.length), float(tr.speed_scaling)
        mc = mpc.cfg
        c.N, c.iterations, c.warmup, c.lookahead = mc.N, mc.iterations, mc.warmup_iterations, mc.speed_lookahead
        c.dt, c.accel_ff = float(mc.dt), float(mc.accel_feedforward)
        c.t = ptr(np.ascontiguousarray(mpc._t, dtype=np.float64))
        self.X, self.U = np.zeros((mc.N + 1, NX)), np.zeros((mc.N, NU))
        c.X, c.U, c.Xw, c.Uw = ptr(self.X), ptr(self.U), ptr(np.zeros((mc.N + 1, NX))), ptr(np.zeros((mc.N, NU)))
        q = mpc.qp_data
        c.qp_data = qp_entry[0]
        c.qp_iw = ptr(np.zeros(max(qp_entry[1][2], 1), dtype=np.int64))
        c.qp_w = ptr(_f64(qp_entry[1][3]))
        self.ins = [_f64(q.nnz_in(i)) for i in range(4)]
        self.outs = [_f64(q.nnz_out(i)) for i in range(7)]
        c.w_in, c.x0, c.stage, c.weights = (ptr(a) for a in self.ins)
        c.h, c.g, c.a, c.lba, c.uba, c.lbx, c.ubx = (ptr(a) for a in self.outs)
        c.w_sol = ptr(_f64(q.nnz_in(0)))
        c.nw, c.na = q.nnz_in(0), q.nnz_out(3)
        maps = mpc.direct.maps
        ip = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_int))  # noqa: E731
        dp = lambda a: a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))  # noqa: E731
        d = mpc.direct
        hp = lib.rxr_hpipm_new(mc.N, NX, NU, d.ng, len(maps["h_dst"]), len(maps["a_dst"]), ip(maps["h_dst"]),
                               ip(maps["a_dst"]), dp(maps["a_sgn"]), ip(maps["w_dst"]), ip(maps["w_isx"]),
                               ip(maps["ba_dst"]), ip(maps["ba_gap"]), *d.options)
        if not hp:
            raise MemoryError("HPIPM's structures could not be allocated")
        self._hp = c.hp = hp
        c.plant = plant_entry[0]
        c.pl_iw = ptr(np.zeros(max(plant_entry[1][2], 1), dtype=np.int64))
        c.pl_w = ptr(_f64(plant_entry[1][3]))
        C = sim.chunks
        c.chunks, c.halt, c.sample_every, c.chunk_s = C, int(sim.cfg.contact == "halt"), SAMPLE_EVERY, CHUNK_S
        c.steer_d = sim.steer_delay_steps
        self.x, self.steer_q = np.zeros(PX), _f64(sim.steer_delay_steps)
        c.x, c.steer_q = ptr(self.x), ptr(self.steer_q)
        c.xs, c.imu = ptr(np.zeros(PX * C)), ptr(np.zeros(3 * C))
        c.px, c.py, c.ps, c.pn, c.pe, c.prog = (ptr(np.zeros(C)) for _ in range(6))
        c.corners = ptr(np.ascontiguousarray(sim._corners, dtype=np.float64))
        self.trace = np.zeros((0, len(COL)))
        self.ms = np.zeros(0)

    @classmethod
    def of(cls, sim, mpc) -> ClosedLoop | None:
        """The loop of ``sim`` driven by ``mpc`` (built once, kept with the simulator), or None."""
        if not codegen.enabled():
            why_not["loop"] = f"python ({codegen.ENV}=0)"
            return None
        if mpc.direct is None:  # conic solves (a test switches the direct call off): the Python loop
            why_not["loop"] = "python (no direct HPIPM call)"
            return None
        got = _loops.get(sim)
        if got is not None and got[0]() is mpc:
            return got[1]
        loop = cls.build(sim, mpc)
        _loops[sim] = (weakref.ref(mpc), loop)
        return loop

    @classmethod
    def build(cls, sim, mpc) -> ClosedLoop | None:
        from robotxr1_cli.env import mpc as mpc_module

        if (mpc.direct is None or sim.track is not mpc.track or sim.cfg.odom_noise_std > 0
                or (mpc_module.NX, mpc_module.NU) != (NX, NU) or mpc.cfg.N < 1 or mpc.cfg.speed_lookahead < 0):
            why_not["loop"] = ("python (no direct HPIPM call, another track, odometry noise, or a horizon or "
                               "lookahead the C loop does not take)")
            return None
        if not isinstance(sim.plant, codegen.Buffered) or not projection.available():
            why_not["loop"] = "python (the plant or the projection is not compiled)"
            return None
        q, f, C = mpc.qp_data, sim.plant.f, sim.chunks
        sizes = ([q.n_in(), q.n_out(), q.nnz_in(0), q.nnz_in(1), q.nnz_in(2), f.n_in(), f.n_out(), f.nnz_in(0),
                  f.nnz_in(1), f.nnz_out(0), f.nnz_out(1)])
        want = [4, 7, mpc.cfg.N * (NX + NU) + NX, NX, N_STAGE * (mpc.cfg.N + 1), 2, 2, PX, 3, PX * C, 3 * C]
        if sizes != want:  # the C side's fixed sizes
            why_not["loop"] = f"python (qp_data or the plant has sizes {sizes}, the C loop {want})"
            return None
        qp, plant = codegen.entry(q), codegen.entry(f)
        if qp is None or plant is None or max(qp[1][:2] + plant[1][:2]) > MAX_ARGS:
            why_not["loop"] = "python (no generated entry point for qp_data or the plant)"
            return None
        lib = _lib()
        if lib is None:
            return None
        try:
            return cls(lib, sim, mpc, qp, plant)
        except (OSError, AttributeError, MemoryError) as e:
            why_not["loop"] = f"python ({type(e).__name__}: {str(e)[:80]})"
            return None

    def drive(self, steps: int, record_from: int = 0, *, pre_p: float = math.inf, pre_t: float = math.inf,
              stop_on_brake: bool = False, t0: float = 0.0, post_t: float = math.inf, p0: float = 0.0,
              ahead: float = math.inf, hi: float = math.inf, lo: float = -math.inf) -> int:
        """Up to ``steps`` periods, samples from period ``record_from`` on; returns why it ended (ALL, ...).

        Early ends: PRE before a period once progress >= ``pre_p`` and time >= ``pre_t``; BRAKE after a solve that
        fell back to braking (its period not driven); after a period, TIME once time - ``t0`` >= ``post_t``, then
        HI, LO and AHEAD for driven = progress - ``p0`` above ``hi``, below ``lo``, or |driven| >= ``ahead``;
        STEP_FALSE when the simulator's step returned False. ``steps_done`` says how many periods were driven.
        """
        c, sim, mpc = self.ctx, self._sim(), self._mpc()
        if sim is None or mpc is None:
            raise RuntimeError("the closed loop's simulator or MPC is gone")
        p = mpc.params
        c.margin, c.v_max, c.v_min = p["track_safety_margin"], p["v_max"], p["v_min"]
        c.a_min, c.a_max = p["a_min"], p["a_max"]
        self.ins[3][:] = mpc._weights
        if mpc.X is None:
            c.has_plan = 0
        else:
            c.has_plan = 1
            self.X[:] = mpc.X
            self.U[:] = mpc.U
        c.shifts, c.solves, c.failures, c.brakes, c.u_writes = mpc._shifts, 0, 0, 0, 0
        self.x[:] = sim.x
        if len(sim._steer_queue) != c.steer_d:
            raise ValueError("the simulator's steering queue has the wrong length")
        self.steer_q[:c.steer_d] = sim._steer_queue
        c.s, c.n, c.progress, c.contact_s = sim.s, sim.n, sim.progress, sim.contact_s
        c.t_chunks, c.collided, c.touching, c.contacts = sim.t_chunks, int(sim.collided), int(sim._touching), sim.contacts
        rows = (max(steps - record_from, 0) * (sim.chunks // SAMPLE_EVERY + 1)) if steps > record_from else 0
        if len(self.trace) < rows:
            self.trace = np.zeros((rows, len(COL)))
        if len(self.ms) < steps:
            self.ms = np.zeros(steps)
        c.trace, c.trace_cap, c.trace_n, c.mark_prev = self.trace.ctypes.data, rows, 0, 0
        c.solve_ms, c.ms_cap, c.ms_n = self.ms.ctypes.data, steps, 0
        c.pre_p, c.pre_t, c.stop_on_brake = pre_p, pre_t, int(stop_on_brake)
        c.t0, c.post_t, c.p0, c.ahead, c.hi, c.lo = t0, post_t, p0, ahead, hi, lo
        why = self._lib.rxr_drive(ctypes.byref(c), steps, record_from)
        # the state back into the Python objects
        sim.x = self.x.copy()
        sim._steer_queue = [float(v) for v in self.steer_q[:c.steer_d]]
        sim.s, sim.n, sim.progress, sim.contact_s = c.s, c.n, c.progress, c.contact_s
        sim.t_chunks, sim.collided, sim._touching, sim.contacts = c.t_chunks, bool(c.collided), bool(c.touching), c.contacts
        if c.mark_prev and sim.samples:
            sim.samples[-1][COL["collision"]] = 1.0
        if c.trace_n:
            sim.samples.extend(np.array(self.trace[:c.trace_n]))
        mpc.X = self.X.copy() if c.has_plan else None
        if c.u_writes:  # a braking solve leaves U as the last success or shift left it, as in Python
            mpc.U = self.U.copy()
        mpc._shifts = c.shifts
        st = mpc.stats
        st.solves += c.solves
        st.failures += c.failures
        st.fallbacks_brake += c.brakes
        st.solve_ms.extend(self.ms[:c.ms_n].tolist())
        if c.failures:
            mpc.lam_x[:] = 0.0
            mpc.lam_a[:] = 0.0
        self.steps_done, self.speed_before = c.steps_done, c.speed_before
        return why

    def __del__(self):
        hp, self._hp = getattr(self, "_hp", None), None
        if hp and getattr(self, "_lib", None) is not None:
            self._lib.rxr_hpipm_free(hp)
