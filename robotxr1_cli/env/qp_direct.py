"""The MPC's QP solved by HPIPM called directly (``hpipm_direct.c``), not through CasADi's ``conic``.

CasADi's HPIPM interface creates every HPIPM structure on each call, and a Python call into a CasADi function
converts each argument. Here ``qp_data`` writes its outputs straight into numpy buffers (``Function.buffer``)
and one C call hands them to HPIPM, whose structures were built once. HPIPM receives the same numbers, with the
same options, as through ``conic``, so it returns the same plan (a test compares them).

``DirectQP.build`` returns None (and says why) when the layout is not the MPC's, the C library cannot be built,
or ``RXR_CODEGEN=0``; the MPC then keeps ``conic``.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from robotxr1_cli.env.codegen import bind, c_library

MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}  # HPIPM's enum hpipm_mode
_SOURCE = Path(__file__).with_name("hpipm_direct.c")
_I, _D = ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)
why_not: dict[str, str] = {}  # the last build's reason for None, for `rxr bench sim`


def _casadi_dir() -> Path:
    return Path(ca.__file__).resolve().parent


def _load(so: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(so))
    lib.rxr_hpipm_stage_offsets.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, _I]
    lib.rxr_hpipm_stage_offsets.restype = ctypes.c_int
    new_args: list[Any] = [ctypes.c_int] * 6 + [_I, _I, _D, _I, _I, _I, _I] + [ctypes.c_int] * 3
    lib.rxr_hpipm_new.argtypes = new_args + [ctypes.c_double, ctypes.c_double]
    lib.rxr_hpipm_new.restype = ctypes.c_void_p
    lib.rxr_hpipm_solve.argtypes = [ctypes.c_void_p] + [_D] * 9 + [_I]
    lib.rxr_hpipm_solve.restype = ctypes.c_int
    lib.rxr_hpipm_free.argtypes = [ctypes.c_void_p]
    lib.rxr_hpipm_free.restype = None
    return lib


class LayoutError(ValueError):
    """The QP's sparsity is not the stage-wise layout the direct call assumes."""


def index_maps(h_sp: ca.Sparsity, a_sp: ca.Sparsity, N: int, nx: int, nu: int, ng: int,
               off: list[int]) -> dict[str, np.ndarray]:
    """Where each nonzero of H and A, each variable and each row of A goes in the C side's stage blocks.

    Variables are x0, u0, x1, u1, ..., xN; A's rows come in stage blocks of nx gap rows
    (x_{k+1} - f(x_k, u_k), coefficient 1 on x_{k+1}) then ng path rows on (x_k, u_k); H is diagonal.
    Raises LayoutError on anything else.
    """
    O_A, O_B, O_b, O_Q, O_S, O_R, O_q, O_r, O_lbx, O_ubx, O_lbu, O_ubu, O_C, O_D, O_lg, O_ug, O_x, O_u = off[:18]
    per, nz, rows = off[18], nx + nu, nx + ng
    nw, na = N * nz + nx, N * rows

    def var(c: int) -> tuple[int, int, bool]:  # (stage, index in x or u, is a state)
        k, j = (c // nz, c % nz) if c < N * nz else (N, c - N * nz)
        return (k, j, True) if j < nx else (k, j - nx, False)

    if h_sp.size1() != nw or a_sp.size() != (na, nw):
        raise LayoutError(f"QP of size {h_sp.size()} / {a_sp.size()}, expected {nw} variables and {na} rows")
    hr, hc = h_sp.get_triplet()
    if any(r != c for r, c in zip(hr, hc, strict=True)):
        raise LayoutError("H is not diagonal")
    h_dst = np.empty(len(hr), dtype=np.int32)
    for i, c in enumerate(hc):
        k, j, isx = var(c)
        h_dst[i] = k * per + (O_Q + j + j * nx if isx else O_R + j + j * nu)
    ar, ac = a_sp.get_triplet()
    a_dst = np.empty(len(ar), dtype=np.int32)
    a_sgn = np.empty(len(ar))
    identity = []
    for i, (r, c) in enumerate(zip(ar, ac, strict=True)):
        k, i_row = divmod(r, rows)
        kc, j, isx = var(c)
        if i_row < nx:  # gap row: -A_k x_k - B_k u_k + x_{k+1}
            if kc == k + 1 and isx and j == i_row:
                a_dst[i], a_sgn[i] = -1, 0.0
                identity.append(i)
            elif kc == k:
                a_dst[i] = k * per + (O_A + i_row + j * nx if isx else O_B + i_row + j * nx)
                a_sgn[i] = -1.0
            else:
                raise LayoutError(f"gap row {r} touches stage {kc}")
        else:
            if kc != k:
                raise LayoutError(f"path row {r} touches stage {kc}")
            p = i_row - nx
            a_dst[i] = k * per + (O_C + p + j * ng if isx else O_D + p + j * ng)
            a_sgn[i] = 1.0
    if len(identity) != N * nx:
        raise LayoutError("a gap row lacks its x_{k+1} coefficient")
    w_dst = np.empty(nw, dtype=np.int32)
    w_isx = np.empty(nw, dtype=np.int32)
    for c in range(nw):
        k, j, isx = var(c)
        w_dst[c] = k * per + (O_x + j if isx else O_u + j)
        w_isx[c] = int(isx)
    ba_dst = np.empty(na, dtype=np.int32)
    ba_gap = np.empty(na, dtype=np.int32)
    for r in range(na):
        k, i_row = divmod(r, rows)
        ba_gap[r] = int(i_row < nx)
        ba_dst[r] = k * per + (O_b + i_row if i_row < nx else O_lg + i_row - nx)
    return {"h_dst": h_dst, "a_dst": a_dst, "a_sgn": a_sgn, "w_dst": w_dst, "w_isx": w_isx, "ba_dst": ba_dst,
            "ba_gap": ba_gap, "identity": np.array(identity, dtype=np.int64)}


class DirectQP:
    """``qp_data`` evaluated into numpy buffers and its QP solved by HPIPM in one C call per solve."""

    def __init__(self, lib: ctypes.CDLL, qp_data: ca.Function, N: int, nx: int, nu: int, ng: int, mode: str,
                 iter_max: int, warm_start: int, tol: float, inf: float):
        self._lib = lib
        off = (ctypes.c_int * 19)()
        lib.rxr_hpipm_stage_offsets(nx, nu, ng, off)
        self.maps = m = index_maps(qp_data.sparsity_out(0), qp_data.sparsity_out(2), N, nx, nu, ng, list(off))
        ptr = lambda a, t: a.ctypes.data_as(t)  # noqa: E731
        self._h = lib.rxr_hpipm_new(N, nx, nu, ng, len(m["h_dst"]), len(m["a_dst"]), ptr(m["h_dst"], _I),
                                    ptr(m["a_dst"], _I), ptr(m["a_sgn"], _D), ptr(m["w_dst"], _I),
                                    ptr(m["w_isx"], _I), ptr(m["ba_dst"], _I), ptr(m["ba_gap"], _I),
                                    MODES[mode], iter_max, warm_start, tol, inf)
        if not self._h:
            raise MemoryError("HPIPM's structures could not be allocated")
        self.ng = ng  # path rows per stage (the closed loop's HPIPM is built with the same)
        self.options = (MODES[mode], iter_max, warm_start, tol, inf)  # rxr_hpipm_new's last five arguments
        self._fb, self._eval = qp_data.buffer()
        self.ins = [np.zeros(qp_data.nnz_in(i)) for i in range(qp_data.n_in())]
        self.outs = [np.zeros(qp_data.nnz_out(i)) for i in range(qp_data.n_out())]
        bind(self._fb, self.ins, self.outs)
        self._eval()  # the x_{k+1} coefficients are constants: the C side takes them to be 1, as they must be here
        if not np.all(self.outs[2][m["identity"]] == 1.0):
            raise LayoutError("a gap row's x_{k+1} coefficient is not 1")
        self._sizes = [len(o) for o in self.outs] + [len(self.ins[0])]
        n_rows, n_cols = qp_data.size1_in(2), qp_data.size2_in(2)
        self.stage_view = self.ins[2].reshape(n_cols, n_rows).T  # the stage data input as its (rows, N+1) matrix
        self.w = np.zeros(qp_data.nnz_in(0))
        self._iter = ctypes.c_int(0)
        self._args = [ptr(a, _D) for a in self.outs] + [ptr(self.ins[0], _D), ptr(self.w, _D), ctypes.byref(self._iter)]
        self.last_status = -1

    @classmethod
    def build(cls, qp_data: ca.Function, **kw) -> DirectQP | None:
        """The direct solver for this ``qp_data``, or None (``why_not["hpipm"]`` says why)."""
        cas = _casadi_dir()
        so, path = c_library("hpipm_direct", _SOURCE, cas / "include", cas, ("hpipm", "blasfeo"))
        if so is None:
            why_not["hpipm"] = path
            return None
        try:
            return cls(_load(so), qp_data, **kw)
        except (OSError, AttributeError, LayoutError, MemoryError) as e:
            why_not["hpipm"] = f"conic ({type(e).__name__}: {str(e)[:80]})"
            return None

    def solve(self, w0: np.ndarray, x0: np.ndarray, stage: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, int, int]:
        """One QP around the plan ``w0``: (solution, HPIPM's status, iterations). The solution is a fresh array.
        Status -1: a lower bound above its upper bound, which CasADi's conic refuses (it raises) before solving."""
        self.ins[0][:] = w0
        self.stage_view[:] = stage
        return self.solve_bound(x0, weights)

    def solve_bound(self, x0: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, int, int]:
        """``solve`` with the plan and the stage data already written into ``ins[0]`` and ``stage_view``."""
        self.ins[1][:] = x0
        self.ins[3][:] = weights
        self._eval()
        _, _, _, lba, uba, lbx, ubx = self.outs
        if np.any(lbx > ubx) or np.any(lba > uba):
            self.last_status = -1
            return self.w.copy(), -1, 0
        status = self._lib.rxr_hpipm_solve(self._h, *self._args)
        self.last_status = status
        return self.w.copy(), status, self._iter.value

    def prepare(self, q: dict) -> tuple[list, np.ndarray, ctypes.c_int]:
        """A QP given as ``conic``'s named inputs (``MPC.qp_inputs``) as the C call's arguments: (arguments,
        the solution array it fills, its iteration counter). For tests and ``rxr bench qp``."""
        ins = [np.ascontiguousarray(np.asarray(ca.DM(q[n]).nonzeros() if n in ("h", "a") else q[n], dtype=float)
                                    .ravel()) for n in ("h", "g", "a", "lba", "uba", "lbx", "ubx", "x0")]
        if [len(a) for a in ins] != self._sizes:
            raise LayoutError(f"QP inputs of sizes {[len(a) for a in ins]}, expected {self._sizes}")
        w, it = np.zeros(len(ins[-1])), ctypes.c_int(0)
        return [a.ctypes.data_as(_D) for a in ins] + [w.ctypes.data_as(_D), ctypes.byref(it)], w, it

    def call(self, args: list) -> int:
        """HPIPM on prepared arguments; returns its status."""
        return self._lib.rxr_hpipm_solve(self._h, *args)

    def solve_inputs(self, q: dict) -> tuple[np.ndarray, int, int]:
        """The same call on a QP given as ``conic``'s named inputs: (solution, status, iterations)."""
        args, w, it = self.prepare(q)
        return w, self.call(args), it.value

    def __del__(self):
        h, self._h = getattr(self, "_h", None), None
        if h and getattr(self, "_lib", None) is not None:
            self._lib.rxr_hpipm_free(h)
