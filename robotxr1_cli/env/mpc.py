"""The kinematic Frenet MPC of the paper, solved by real-time iteration with HPIPM.

State x = [s, n, alpha, v, delta], input u = [a, ddelta, eps_n, eps_lat]
(the last two are slacks of the soft track and lateral-acceleration limits).
Horizon N = 40 at 20 Hz. The QP of one Gauss-Newton SQP step is built once
per MPC (one per Roller, reused across rollouts) as CasADi functions; each solve evaluates it at the
shifted previous plan, with the 11 parameters and the per-stage track data
(curvature, reference speed, corridor) as numbers, and calls HPIPM.
Curvature and bounds are taken per stage at the s of the previous plan, so
no interpolant sits inside the QP (it costs 2-3x per solve otherwise).

Failure handling: a QP that HPIPM does not solve, or a plan with NaNs,
falls back to the previous plan shifted by one stage, and after 10 such
steps in a row to a stop command; failures are counted, never raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import casadi as ca
import numpy as np

from robotxr1_cli.env.codegen import compiled
from robotxr1_cli.env.qp_direct import DirectQP
from robotxr1_cli.params import DEFAULTS, NAMES

NX, NU = 5, 4
W_NAMES = ("qv", "qn", "qalpha", "qac", "qddelta", "alat_max", "a_min", "a_max")
SLACK_LIN, SLACK_QUAD = 100.0, 1000.0
U_REG = 1e-4


@dataclass
class MPCConfig:
    """The MPC's fixed settings: horizon N, step dt (s), wheelbase (m), steering limits (rad, rad/s), HPIPM options."""

    N: int = 40
    dt: float = 0.05
    wheelbase: float = 0.307
    delta_max: float = 0.4
    ddelta_max: float = 3.2
    iterations: int = 1  # SQP iterations per solve (RTI = 1)
    warmup_iterations: int = 5  # on the first solve from a cold start
    hpipm_mode: str = "speed_abs"
    qp_tol: float = 1e-5  # HPIPM residual tolerances (RTI needs no tighter QP than this)
    speed_lookahead: int = 3  # plan stage whose speed is sent as the command (the race stack's MPC: 3 nodes ahead)
    accel_feedforward: float = 0.0  # share of the planned acceleration sent as feed-forward (the race stack: none)


class Command(NamedTuple):
    """One MPC output: speed (m/s), steering angle (rad), acceleration feed-forward (m/s^2), and whether it solved."""

    speed: float  # [m/s] requested speed
    steer: float  # [rad] requested steering angle
    accel: float  # [m/s^2] acceleration feed-forward
    ok: bool  # False: this step fell back (shifted plan or braking)


@dataclass
class MPCStats:
    """An MPC's counters: solves, failed solves, fallbacks to a stop command, and each solve's wall time (ms)."""

    solves: int = 0
    failures: int = 0
    fallbacks_brake: int = 0
    solve_ms: list = field(default_factory=list)


def _kin(x, u, kappa, L):
    s, n, alpha, v, delta = (x[i] for i in range(NX))
    sdot = v * ca.cos(alpha) / (1 - kappa * n)
    return ca.vertcat(sdot, v * ca.sin(alpha), v * ca.tan(delta) / L - kappa * sdot, u[0], u[1])


def _rk4(x, u, kappa, L, dt):
    k1 = _kin(x, u, kappa, L)
    k2 = _kin(x + dt / 2 * k1, u, kappa, L)
    k3 = _kin(x + dt / 2 * k2, u, kappa, L)
    k4 = _kin(x + dt * k3, u, kappa, L)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


N_STAGE_DATA = 6  # kappa, vref, n_left, n_right, v_lb, v_ub


def build_qp_function(cfg: MPCConfig) -> ca.Function:
    """QP data of one Gauss-Newton step, as one SX function.

    qp_data(wbar, x0, stage[N_STAGE_DATA x N+1], weights[len(W_NAMES)]) ->
    (H, g, A, lba, uba, lbx, ubx) for HPIPM, with variables ordered
    x0, u0, x1, u1, ..., xN and each stage's gap rows before its path rows.
    """
    N, dt, L = cfg.N, cfg.dt, cfg.wheelbase
    nz = NX + NU
    nw = N * nz + NX
    w = ca.SX.sym("w", nw)
    x0 = ca.SX.sym("x0", NX)
    P = ca.SX.sym("stage", N_STAGE_DATA, N + 1)
    q = ca.SX.sym("weights", len(W_NAMES))
    qv, qn, qalpha, qac, qddelta, alat_max, a_min, a_max = (q[i] for i in range(len(W_NAMES)))
    xs = [w[k * nz:k * nz + NX] for k in range(N)] + [w[N * nz:]]
    us = [w[k * nz + NX:(k + 1) * nz] for k in range(N)]
    # symbolic rows and bounds: CasADi SX expressions mixed with plain numbers
    G: list[Any] = []
    lbg: list[Any] = []
    ubg: list[Any] = []
    J: Any = 0
    big = 1e3
    for k in range(N + 1):
        x = xs[k]
        kap, vref, nl, nr = P[0, k], P[1, k], P[2, k], P[3, k]
        J += qn * x[1] ** 2 + qalpha * x[2] ** 2 + qv * (x[3] - vref) ** 2 + U_REG * (x[0] ** 2 + x[4] ** 2)
        if k == N:
            break
        u = us[k]
        J += qac * u[0] ** 2 + qddelta * u[1] ** 2 + U_REG * (u[0] ** 2 + u[1] ** 2)
        J += SLACK_QUAD * (u[2] ** 2 + u[3] ** 2) + SLACK_LIN * (u[2] + u[3])
        G.append(xs[k + 1] - _rk4(x, u, kap, L, dt))
        lbg += [0.0] * NX
        ubg += [0.0] * NX
        alat = x[3] ** 2 * ca.tan(x[4]) / L
        G.append(ca.vertcat(x[1] + u[2], x[1] - u[2], alat + u[3], alat - u[3]))
        lbg += [-nr, -big, -big, -alat_max]
        ubg += [big, nl, alat_max, big]
    G = ca.vertcat(*G)
    A = ca.jacobian(G, w)
    # linearise: lbg <= G(wbar) + A (w - wbar) <= ubg
    off = G - ca.mtimes(A, w)
    lba = ca.vertcat(*lbg) - off
    uba = ca.vertcat(*ubg) - off
    H, grad = ca.hessian(J, w)  # J is quadratic in w: H is exact and constant
    g = grad - ca.mtimes(H, w)  # linear term of the absolute form 0.5 w'Hw + g'w
    H = H + 1e-6 * ca.SX.eye(nw)
    lbx: list[Any] = []
    ubx: list[Any] = []
    for k in range(N + 1):
        if k == 0:
            lbx += [x0[i] for i in range(NX)]
            ubx += [x0[i] for i in range(NX)]
        else:
            lbx += [-big, -big, -big, P[4, k], -cfg.delta_max]
            ubx += [big, big, big, P[5, k], cfg.delta_max]
        if k < N:
            lbx += [a_min, -cfg.ddelta_max, 0, 0]
            ubx += [a_max, cfg.ddelta_max, big, big]
    f = ca.Function(
        "qp_data", [w, x0, P, q],
        [H, g, A, lba, uba, ca.vertcat(*lbx), ca.vertcat(*ubx)],
        ["w", "x0", "stage", "weights"], ["h", "g", "a", "lba", "uba", "lbx", "ubx"],
    )
    return f


class MPC:
    """Built once per track; ``set_params`` changes the 11 parameters between solves."""

    def __init__(self, track, cfg: MPCConfig | None = None):
        self.track = track
        self.cfg = c = cfg or MPCConfig()
        self.qp_data = compiled(build_qp_function(c))  # generated C, cached per configuration (env/codegen.py)
        self.nw = self.qp_data.size1_in(0)
        H_sp = self.qp_data.sparsity_out(0)
        A_sp = self.qp_data.sparsity_out(2)
        self.nc = A_sp.size1()
        iter_max, warm_start, inf = 50, 1, 1e3
        hpipm = {"mode": c.hpipm_mode, "iter_max": iter_max, "warm_start": warm_start,
                 "res_g_max": c.qp_tol, "res_b_max": c.qp_tol, "res_d_max": c.qp_tol, "res_m_max": c.qp_tol}
        opts = {
            "N": c.N,
            "nx": [NX] * (c.N + 1),
            "nu": [NU] * c.N + [0],
            "ng": [4] * c.N + [0],
            "inf": inf,
            "hpipm": hpipm,
            "error_on_fail": False,
        }
        self.qp = ca.conic("kmpc", "hpipm", {"h": H_sp, "a": A_sp}, opts)  # type: ignore[arg-type]  # casadi's stub wants one value type per dict
        # the same HPIPM on the same numbers, called directly (env/qp_direct.py); None: conic solves
        self.direct = DirectQP.build(self.qp_data, N=c.N, nx=NX, nu=NU, ng=4, mode=c.hpipm_mode,
                                     iter_max=iter_max, warm_start=warm_start, tol=c.qp_tol, inf=inf)
        self._t = np.arange(c.N + 1) * c.dt  # each stage's time ahead [s]
        self.params = dict(DEFAULTS)
        self.stats = MPCStats()
        self.reset()

    def reset(self):
        """Forget the plan and the QP multipliers, so the next solve starts cold (with the warm-up iterations)."""
        self.X: Any = None  # (N+1, NX) plan, None until the first solve
        self.U: Any = None  # (N, NU)
        self.lam_x = np.zeros(self.nw)
        self.lam_a = np.zeros(self.nc)
        self._shifts = 0

    def set_params(self, params: dict):
        """Use these parameters over the defaults from the next solve on; unknown names are ignored."""
        p = dict(DEFAULTS)
        p.update({k: float(v) for k, v in params.items() if k in NAMES})
        self.params = p
        self._weights = np.array([p[k] for k in W_NAMES])

    def snapshot(self) -> dict:
        """The running MPC's state: plan, multipliers, fallback count and parameters (``restore`` continues from it)."""
        cp = lambda a: None if a is None else np.array(a, copy=True)  # noqa: E731
        return {"X": cp(self.X), "U": cp(self.U), "lam_x": cp(self.lam_x), "lam_a": cp(self.lam_a),
                "shifts": self._shifts, "params": dict(self.params)}

    def restore(self, snap: dict) -> None:
        """Continue from a ``snapshot`` of an MPC of the same track and settings (its statistics restart)."""
        cp = lambda a: None if a is None else np.array(a, copy=True)  # noqa: E731
        self.X, self.U = cp(snap["X"]), cp(snap["U"])
        self.lam_x, self.lam_a = np.array(snap["lam_x"], dtype=float), np.array(snap["lam_a"], dtype=float)
        self._shifts = snap["shifts"]
        self.set_params(snap["params"])
        self.stats = MPCStats()

    # ------------------------------------------------------------------
    def _initial_plan(self, x0):
        c = self.cfg
        X = np.tile(x0, (c.N + 1, 1)).astype(float)
        X[:, 0] = x0[0] + x0[3] * c.dt * np.arange(c.N + 1)
        X[:, 2] = 0.0
        return X, np.zeros((c.N, NU))

    def _stage_data(self, X, x0, out=None):
        """Each stage's curvature, reference speed, corridor (left, right) and speed bounds at the plan's s, as a
        (6, N+1) array (written into ``out`` when given: the direct solver's input buffer)."""
        p = self.params
        kappa, vref, dl, dr = self.track.mpc_lookup(X[:, 0])
        margin = p["track_safety_margin"]
        nl = dl - margin
        nr = dr - margin
        narrow = nl + nr < 0.05  # a corridor narrower than nothing: keep its middle
        if narrow.any():
            mid = 0.5 * (nl - nr)
            nl = np.where(narrow, mid + 0.025, nl)
            nr = np.where(narrow, -mid + 0.025, nr)
        # speed bounds loosened to what is reachable from the current speed,
        # so a v_max below the current speed never makes the QP infeasible
        t = self._t
        vub = np.maximum(p["v_max"], x0[3] + p["a_min"] * t)
        vlb = np.minimum(np.minimum(p["v_min"], x0[3] + p["a_max"] * t), vub)
        # vref is not clipped: v_min and v_max bound the state, the cost pulls toward the scaled raceline
        rows = (kappa, vref, nl, nr, vlb, vub)
        if out is None:
            return np.vstack(rows)
        for i, r in enumerate(rows):
            out[i] = r
        return out

    def _pack(self, X, U, out=None):
        nz = NX + NU
        w = np.empty(self.nw) if out is None else out
        body = w[: self.cfg.N * nz].reshape(self.cfg.N, nz)
        body[:, :NX] = X[:-1]
        body[:, NX:] = U
        w[self.cfg.N * nz:] = X[-1]
        return w

    def _unpack(self, w):
        nz = NX + NU
        N = self.cfg.N
        body = w[: N * nz].reshape(N, nz)
        return np.vstack([body[:, :NX], w[N * nz:][None, :]]), body[:, NX:].copy()

    def _shift(self, X, U, x0):
        X = np.vstack([X[1:], X[-1:]])
        U = np.vstack([U[1:], U[-1:]])
        X[-1, 0] = X[-2, 0] + X[-2, 3] * self.cfg.dt
        X[0] = x0
        return X, U

    def qp_inputs(self, X, U, x0) -> dict:
        """The QP of one SQP iteration around the plan (X, U) from x0, as the conic solver's named inputs (with the
        warm start); ``rxr bench qp`` hands the same inputs to other solvers."""
        w0 = self._pack(X, U)
        d = self.qp_data(w0, x0, self._stage_data(X, x0), self._weights)
        return dict(h=d[0], g=d[1], a=d[2], lba=d[3], uba=d[4], lbx=d[5], ubx=d[6], x0=w0, lam_x0=self.lam_x,
                    lam_a0=self.lam_a)

    def _iterate(self, X, U, x0):
        if self.direct is not None:
            d = self.direct
            self._pack(X, U, out=d.ins[0])
            self._stage_data(X, x0, out=d.stage_view)
            w, status, _ = d.solve_bound(x0, self._weights)
            # HPIPM status 2 (minimum step length) ends at a usable point, as below; multipliers stay zero: HPIPM
            # warm-starts from the primal plan only (conic's lam_x0 and lam_a0 never reach it either)
            if status not in (0, 2) or not np.all(np.isfinite(w)):
                return None
            return self._unpack(w)
        try:
            sol = self.qp(**self.qp_inputs(X, U, x0))
        except RuntimeError:
            return None
        st = self.qp.stats()
        # HPIPM status 2 (minimum step length) ends at a usable, slightly
        # less precise point; a NaN plan is still rejected below.
        if not st["success"] and st.get("return_status") != 2:
            return None
        w = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(w)):
            return None
        self.lam_x = np.asarray(sol["lam_x"]).ravel()
        self.lam_a = np.asarray(sol["lam_a"]).ravel()
        return self._unpack(w)

    def command(self, ok: bool) -> Command:
        """The Ackermann command sent to the car from the current plan."""
        c = self.cfg
        k = min(c.speed_lookahead, c.N)
        return Command(float(self.X[k, 3]), float(self.X[1, 4]), c.accel_feedforward * float(self.U[0, 0]), ok)

    def solve(self, x0) -> Command:
        """One control step from the Frenet state x0 = [s, n, alpha, v, delta].

        Returns the Command (speed, steering angle, acceleration feed-forward,
        ok). Never raises on solver trouble: falls back to the shifted plan,
        then to a stop command (the speed loop brakes).
        """
        t0 = time.perf_counter()
        x0 = np.array(x0, dtype=float)
        if self.X is None:
            X, U = self._initial_plan(x0)
            iters = self.cfg.warmup_iterations
        else:
            # keep s continuous with the plan across the lap wrap
            L = self.track.length
            x0[0] = self.X[1, 0] + (x0[0] - self.X[1, 0] + L / 2) % L - L / 2
            X, U = self._shift(self.X, self.U, x0)
            iters = self.cfg.iterations
        ok = True
        for _ in range(iters):
            out = self._iterate(X, U, x0)
            if out is None:
                ok = False
                break
            X, U = out
        self.stats.solves += 1
        if ok:
            self.X, self.U, self._shifts = X, U, 0
            if X[0, 0] > 2 * self.track.length:  # keep s bounded over long runs
                self.X[:, 0] -= self.track.length
        else:
            self.stats.failures += 1
            self.lam_x[:] = 0.0
            self.lam_a[:] = 0.0
            self._shifts += 1
            if self.X is None or self._shifts > 10:
                self.stats.fallbacks_brake += 1
                self.X = None
                self.stats.solve_ms.append((time.perf_counter() - t0) * 1e3)
                return Command(0.0, 0.0, 0.0, False)  # stop: the speed loop brakes
            self.X, self.U = self._shift(self.X, self.U, x0)
        self.stats.solve_ms.append((time.perf_counter() - t0) * 1e3)
        return self.command(ok)
