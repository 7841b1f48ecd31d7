"""The compiled inner loop: generated C for the MPC's QP data and the plant drives exactly as CasADi's virtual
machine does, builds once per configuration (two processes at once included) and falls back without a compiler."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from robotxr1_cli.env import codegen
from robotxr1_cli.env.rollout import Roller, RolloutConfig

PARAMS = [{}, {"v_min": -2.0, "v_max": -1.0}, {"qn": 0.0, "track_safety_margin": 0.9},
          {"v_max": 2.5, "qac": 1.0, "alat_max": 3.0}]


def _rollouts(track: str, on: bool, monkeypatch) -> list:
    monkeypatch.setenv(codegen.ENV, "1" if on else "0")
    roller = Roller(RolloutConfig(track=track, protocol="paper"))
    used = codegen.path_used()
    assert (used["qp_data"] == "codegen") == on and (used["plant"] == "codegen") == on, used
    assert (roller.mpc.direct is not None) == on  # RXR_CODEGEN=0: CasADi's conic, the path before this one
    return [roller.run(p, keep_trace=True) for p in PARAMS]


@pytest.mark.slow
@pytest.mark.parametrize("track", ["grand_tour", "circle"])
def test_the_compiled_loop_drives_as_the_virtual_machine_does(track, monkeypatch):
    if codegen.compiler() is None:
        pytest.skip("no C compiler: the virtual machine is the only path")
    fast, vm = _rollouts(track, True, monkeypatch), _rollouts(track, False, monkeypatch)
    for p, a, b in zip(PARAMS, fast, vm):
        assert a.solves == b.solves and a.crashed == b.crashed and a.solver_failures == b.solver_failures, p
        assert np.allclose(a.trace, b.trace, rtol=0, atol=1e-9), p  # every 50 Hz sample, the commands' effect
        for k, v in b.metrics.items():
            assert a.metrics[k] == pytest.approx(v, abs=1e-9), (p, k)
    assert len({tuple(sorted(r.metrics.items())) for r in vm}) == len(PARAMS)  # the sets drive differently


def _square() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("rxr_probe", [x], [ca.sumsqr(x) + ca.sin(x[0])])


def test_without_a_compiler_or_switched_off_the_function_runs_as_it_is(monkeypatch, tmp_path):
    monkeypatch.setenv("RXR_CODEGEN_DIR", str(tmp_path / "codegen"))
    f = _square()
    monkeypatch.setenv(codegen.ENV, "0")
    assert codegen.compiled(f) is f and codegen.path_used()["rxr_probe"] == "vm (RXR_CODEGEN=0)"
    monkeypatch.setenv(codegen.ENV, "1")
    monkeypatch.setattr(codegen, "compiler", lambda: None)
    assert codegen.compiled(f) is f and codegen.path_used()["rxr_probe"] == "vm (no C compiler)"
    monkeypatch.setattr(codegen, "compiler", lambda: ("/nonexistent/cc", "cc 0"))
    assert codegen.compiled(f) is f and codegen.path_used()["rxr_probe"].startswith("vm (build failed")
    assert not list((tmp_path / "codegen").glob("*.so"))  # nothing half-built is left to load


PROBE = """
import casadi as ca, sys
from robotxr1_cli.env import codegen
x = ca.SX.sym("x", 3)
g = codegen.compiled(ca.Function("rxr_probe", [x], [ca.sumsqr(x) + ca.sin(x[0])]))
print(codegen.path_used()["rxr_probe"], float(g([1.0, 2.0, 3.0])))
"""


def test_two_processes_build_one_library_and_a_third_reuses_it(tmp_path):
    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    env = {**os.environ, "RXR_CODEGEN_DIR": str(tmp_path / "codegen"), codegen.ENV: "1"}
    procs = [subprocess.Popen([sys.executable, "-c", PROBE], env=env, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=300)[0].split() for p in procs]
    want = 1 + 4 + 9 + np.sin(1.0)
    assert all(o[0] == "codegen" and float(o[1]) == pytest.approx(want, abs=1e-12) for o in outs), outs
    libs = list((tmp_path / "codegen").glob("rxr_probe-*.so"))
    assert len(libs) == 1 and not list((tmp_path / "codegen").glob("tmp*"))
    mtime = libs[0].stat().st_mtime_ns
    third = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=300)
    assert third.stdout.split()[0] == "codegen" and libs[0].stat().st_mtime_ns == mtime  # reused, not rebuilt


def _direct_or_skip(roller: Roller):
    from robotxr1_cli.env.qp_direct import why_not

    if roller.mpc.direct is None:
        pytest.skip(f"HPIPM's direct call is not built here: {why_not.get('hpipm')}")
    return roller.mpc.direct


def test_the_direct_hpipm_call_returns_conics_answer_to_the_last_bit(monkeypatch):
    from robotxr1_cli.eval.bench import record_qps

    monkeypatch.setenv(codegen.ENV, "1")
    roller, qps = record_qps(RolloutConfig(track="grand_tour"), PARAMS[:2], 40)
    direct = _direct_or_skip(roller)
    assert len(qps) == 80
    iterations = set()
    for q in qps:
        ref = roller.mpc.qp(**q)
        st = roller.mpc.qp.stats()
        w, status, it = direct.solve_inputs(q)
        assert np.array_equal(w, np.asarray(ref["x"]).ravel())  # the same numbers in, the same plan out
        assert (status, it) == (st["return_status"], st["iter_count"])
        iterations.add(it)
    assert len(iterations) > 1  # warm and hard QPs among them, not one easy case repeated


@pytest.mark.slow
@pytest.mark.parametrize("track", ["grand_tour", "circle"])
def test_the_direct_hpipm_call_drives_exactly_as_conic_does(track, monkeypatch):
    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track=track, protocol="paper"))
    direct = _direct_or_skip(roller)
    for p in PARAMS:
        roller.mpc.direct = direct
        a = roller.run(p, keep_trace=True)
        roller.mpc.direct = None  # CasADi's conic interface, the same compiled QP data
        b = roller.run(p, keep_trace=True)
        assert a.solves == b.solves and a.solver_failures == b.solver_failures, p
        assert np.array_equal(a.trace, b.trace), p
        assert a.metrics == b.metrics, p


def test_the_direct_call_refuses_a_qp_that_is_not_stagewise():
    from robotxr1_cli.env.qp_direct import LayoutError, index_maps

    N, nx, nu, ng = 2, 2, 1, 1
    nw, na = N * (nx + nu) + nx, N * (nx + ng)
    off = list(range(19))
    dense_h = ca.Sparsity.dense(nw, nw)
    a = ca.Sparsity.dense(na, nw)
    with pytest.raises(LayoutError, match="H is not diagonal"):
        index_maps(dense_h, a, N, nx, nu, ng, off)
    with pytest.raises(LayoutError, match="touches stage"):  # a dense A couples every stage
        index_maps(ca.Sparsity.diag(nw), a, N, nx, nu, ng, off)
    with pytest.raises(LayoutError, match="expected"):
        index_maps(ca.Sparsity.diag(nw + 1), a, N, nx, nu, ng, off)


def test_bounds_that_cross_are_refused_before_hpipm_as_conic_refuses_them(monkeypatch):
    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track="circle"))
    direct = _direct_or_skip(roller)
    roller.run({})
    mpc = roller.mpc
    X, U = mpc.X, mpc.U
    x0 = X[0].copy()
    stage = mpc._stage_data(X, x0)
    stage[4] = stage[5] + 1.0  # every speed's lower bound above its upper one
    _, status, iters = direct.solve(mpc._pack(X, U), x0, stage, mpc._weights)
    assert (status, iters) == (-1, 0)
    d = mpc.qp_data(mpc._pack(X, U), x0, stage, mpc._weights)
    with pytest.raises(RuntimeError):
        mpc.qp(h=d[0], g=d[1], a=d[2], lba=d[3], uba=d[4], lbx=d[5], ubx=d[6])
    def crossed(X, x0, out=None):
        if out is None:
            return stage
        out[:] = stage
        return out

    monkeypatch.setattr(mpc, "_stage_data", crossed)
    assert mpc._iterate(X, U, x0) is None  # the MPC falls back, on either path
    mpc.direct = None
    assert mpc._iterate(X, U, x0) is None


@pytest.mark.parametrize("track", ["grand_tour", "circle"])
def test_the_c_projection_gives_the_numpy_projection_to_the_last_bit(track, monkeypatch):
    from robotxr1_cli.env import projection
    from robotxr1_cli.env.tracks import load_track

    tr = load_track(track)
    rng = np.random.default_rng(1)
    monkeypatch.setenv(codegen.ENV, "1")
    if not projection.available():
        pytest.skip("no C compiler: numpy projects")
    for trial in range(400):
        guess = rng.uniform(-tr.length, 2 * tr.length)  # windows that wrap around the lap line included
        s = guess + rng.uniform(0.0, 0.2, 5)
        x, y = tr.frenet_to_cartesian(s, rng.uniform(-1.5, 1.5) + rng.uniform(-0.05, 0.05, 5))
        if trial % 50 == 0:
            x[2] = np.nan  # a blown-up plant: NaN out where numpy gives NaN
        monkeypatch.setenv(codegen.ENV, "1")
        c = tr.cartesian_to_frenet(x, y, s_guess=guess, window=3.0)
        monkeypatch.setenv(codegen.ENV, "0")
        py = tr.cartesian_to_frenet(x, y, s_guess=guess, window=3.0)
        for a, b in zip(c, py):
            assert np.array_equal(a, b, equal_nan=True), (trial, a, b)
    assert np.isnan(c[0]).sum() == 0 and np.all((c[0] >= 0) & (c[0] < tr.length))


def test_two_threads_projecting_on_one_track_get_their_own_answers(monkeypatch):
    """deploy-chat's twin projects on the cached track while the car's thread does: neither sees the other's points."""
    import threading

    from robotxr1_cli.env import projection
    from robotxr1_cli.env.tracks import load_track

    monkeypatch.setenv(codegen.ENV, "1")
    if not projection.available():
        pytest.skip("no C compiler: numpy projects")
    tr = load_track("grand_tour")
    cases = []
    for k, guess in enumerate((10.0, 40.0)):  # two threads, two stretches of the lap far apart
        s = guess + np.linspace(0.0, 0.2, 5)
        x, y = tr.frenet_to_cartesian(s, np.full(5, 0.3 * k))
        cases.append((x, y, guess, tr.cartesian_to_frenet(x, y, s_guess=guess)))
    wrong = [0, 0]
    start = threading.Barrier(2)

    def work(i):
        x, y, guess, want = cases[i]
        start.wait()
        for _ in range(20_000):
            got = tr.cartesian_to_frenet(x, y, s_guess=guess)
            wrong[i] += not (np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert wrong == [0, 0]


WALL = {"qn": 0.0, "qalpha": 0.0, "v_min": 5.0}  # into the wall within seconds: the contact paths


def _c_loop_or_skip(roller):
    from robotxr1_cli.env.closed_loop import ClosedLoop, why_not

    loop = ClosedLoop.of(roller.sim, roller.mpc)
    if loop is None:
        pytest.skip(f"the closed loop runs in Python here: {why_not.get('loop')}")
    return loop


def _python_loop(m):
    from robotxr1_cli.env.closed_loop import ClosedLoop

    m.setattr(ClosedLoop, "of", classmethod(lambda cls, sim, mpc: None))


@pytest.mark.slow
@pytest.mark.parametrize("track,protocol", [("grand_tour", "paper"), ("circle", "paper"), ("grand_tour", "train"),
                                            ("circle", "train")])
def test_the_loop_in_c_drives_exactly_as_the_python_loop(track, protocol, monkeypatch):
    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track=track, protocol=protocol))
    _c_loop_or_skip(roller)
    sets = [*PARAMS, WALL]
    c = [roller.run(p, keep_trace=True) for p in sets]
    with monkeypatch.context() as m:
        _python_loop(m)
        py = [roller.run(p, keep_trace=True) for p in sets]
    for p, a, b in zip(sets, c, py):
        assert (a.solves, a.solver_failures, a.crashed, a.crash_time, a.contacts, a.contact_s, a.laps, a.windows) == (
            b.solves, b.solver_failures, b.crashed, b.crash_time, b.contacts, b.contact_s, b.laps, b.windows), p
        assert np.array_equal(a.trace, b.trace), p  # every sample, to the last bit
        assert a.metrics == b.metrics, p
    assert c[-1].contacts > 0 and len({tuple(sorted(r.metrics.items())) for r in c}) == len(sets)


def test_a_drive_in_c_hands_the_python_loop_the_exact_state(monkeypatch):
    from robotxr1_cli.env.rollout import drive

    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track="grand_tour"))
    _c_loop_or_skip(roller)
    ends = []
    for split in (True, False):
        roller.start({"v_max": 3.0})
        with monkeypatch.context() as m:
            if split:
                drive(roller.sim, roller.mpc, 60, record_from=10)  # in C
            _python_loop(m)
            if split:
                drive(roller.sim, roller.mpc, 60)
            else:
                drive(roller.sim, roller.mpc, 120, record_from=10)
        sim, mpc = roller.sim, roller.mpc
        ends.append((sim.trace(), sim.x.copy(), sim.s, sim.progress, sim.t_chunks, list(sim._steer_queue),
                     mpc.X.copy(), mpc.U.copy(), mpc.stats.solves))
    (ta, *a), (tb, *b) = ends
    assert len(ta) == 275 and np.array_equal(ta, tb)  # 110 periods recorded at 50 Hz
    for x, y in zip(a, b):
        assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y


def test_the_twins_check_in_c_gives_the_python_checks_verdicts(monkeypatch):
    from robotxr1_cli.env.rollout import drive
    from robotxr1_cli.env.twin import DigitalTwin, Intent

    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track="grand_tour"))
    roller.start()
    drive(roller.sim, roller.mpc, 100)
    cases = [({}, None), (WALL, None), ({}, True), ({"v_max": -1.5, "v_min": -2.0}, Intent("forward", 2.0)),
             ({"v_max": 0.3, "v_min": 0.0}, True), ({"v_max": -1.5, "v_min": -2.0}, True)]
    twin = DigitalTwin(roller.track)
    _c_loop_or_skip(twin)
    kinds = set()
    for params, intent in cases:
        a = twin.check_from(roller.sim, roller.mpc, params, intent)
        with monkeypatch.context() as m:
            _python_loop(m)
            b = twin.check_from(roller.sim, roller.mpc, params, intent)
        assert replace(a, check_s=0.0) == replace(b, check_s=0.0), (params, intent)
        kinds.add(a.kind)
    assert kinds == {"ok", "contact", "forward", "backward"}


def test_odometry_noise_or_the_switch_keeps_the_python_loop(monkeypatch):
    from robotxr1_cli.env.closed_loop import ClosedLoop
    from robotxr1_cli.env.sim.simulator import SimConfig, Simulator

    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track="circle"))
    _c_loop_or_skip(roller)
    noisy = Simulator(roller.track, SimConfig(odom_noise_std=0.02))
    assert ClosedLoop.of(noisy, roller.mpc) is None  # numpy draws the noise
    monkeypatch.setenv(codegen.ENV, "0")
    assert ClosedLoop.of(roller.sim, roller.mpc) is None


def test_failed_solves_fall_back_in_c_exactly_as_in_python(monkeypatch):
    """A NaN weight fails every solve: the shifted plan for ten periods, then the brake; back on sane weights the
    next solve starts cold with the warm-up iterations. Both loops, period by period, to the last bit."""
    from robotxr1_cli.env.rollout import drive

    monkeypatch.setenv(codegen.ENV, "1")
    roller = Roller(RolloutConfig(track="grand_tour"))
    _c_loop_or_skip(roller)
    ends = []
    for python in (False, True):
        with monkeypatch.context() as m:
            if python:
                _python_loop(m)
            sim, mpc = roller.sim, roller.mpc
            roller.start()
            drive(sim, mpc, 30)
            mpc.set_params({"qv": float("nan")})
            drive(sim, mpc, 15)
            braked = mpc.X is None
            u_braked = mpc.U.copy()  # a braking solve keeps the last shifted plan's inputs
            mpc.set_params({})
            drive(sim, mpc, 40)
            st = mpc.stats
            ends.append((sim.trace(), sim.x.copy(), mpc.X.copy(), u_braked, st.solves, st.failures,
                         st.fallbacks_brake, braked))
    (ta, xa, Xa, ua, *a), (tb, xb, Xb, ub, *b) = ends
    assert np.array_equal(ta, tb) and np.array_equal(xa, xb) and np.array_equal(Xa, Xb) and np.array_equal(ua, ub)
    assert a == b
    solves, failures, brakes, braked = a
    # ten shifts, then the brake; back on sane weights the plan returns (mpc.X was copied above), until the car,
    # slowed and off its line, meets a wall
    assert failures >= 11 and brakes >= 1 and braked and solves > 1 + 30 + 15
