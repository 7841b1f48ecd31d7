import numpy as np
import pytest

from robotxr1_cli.env.mpc import MPC, MPCConfig
from robotxr1_cli.env.rollout import Roller, RolloutConfig
from robotxr1_cli.env.sim.simulator import COL


def test_mpc_holds_the_raceline_on_straight_and_curve(oval):
    roller = Roller(RolloutConfig(track="oval", settle_s=3.0, record_samples=500))
    res = roller.run({"v_max": 3.0, "qn": 50}, keep_trace=True)
    assert not res.crashed and res.solver_failures == 0
    tr = res.trace
    k = np.abs(oval.kappa_at(tr[:, COL["s"]]))
    straight, curve = k < np.quantile(k, 0.25), k > np.quantile(k, 0.75)
    assert straight.sum() > 50 and curve.sum() > 50
    assert np.sqrt(np.mean(tr[straight, COL["d"]] ** 2)) < 0.05
    assert np.sqrt(np.mean(tr[curve, COL["d"]] ** 2)) < 0.10
    assert np.mean(tr[:, COL["s_speed"]]) == pytest.approx(3.0, abs=0.1)


def test_parameters_change_without_rebuild(oval):
    mpc = MPC(oval, MPCConfig())
    qp = mpc.qp
    x0 = np.array([oval.straight_start(), 0.0, 0.0, 3.0, 0.0])
    mpc.set_params({"v_max": 2.0})
    mpc.solve(x0)
    mpc.set_params({"v_min": -2, "v_max": -1})
    cmd = mpc.solve(x0)
    assert mpc.qp is qp  # the same compiled solver
    assert cmd.speed < 2.0  # reversing request: the commanded speed drops at once (the speed loop brakes)
    assert mpc.X[-1, 3] < 0.0  # and the plan ends driving backwards


def test_forced_solver_failure_is_survived_and_counted(oval, monkeypatch):
    from robotxr1_cli.env.closed_loop import ClosedLoop

    # the failures are injected into the Python solve, so the Python loop drives; tests/test_codegen.py checks that
    # the loop in C falls back exactly as this one does
    monkeypatch.setattr(ClosedLoop, "of", classmethod(lambda cls, sim, mpc: None))
    roller = Roller(RolloutConfig(track="oval", settle_s=1.0, record_samples=250))
    clean = roller.run({})
    # fail 3 solves mid-run (shifted plan), then 15 in a row (braking fallback)
    import robotxr1_cli.env.mpc as m

    calls = {"n": 0}
    orig = m.MPC._iterate

    def flaky(self, X, U, x0):
        calls["n"] += 1
        if 20 <= calls["n"] < 23 or 60 <= calls["n"] < 75:
            return None
        return orig(self, X, U, x0)

    m.MPC._iterate = flaky
    try:
        res = roller.run({})
    finally:
        m.MPC._iterate = orig
    assert res.solver_failures == 18
    assert roller.mpc.stats.fallbacks_brake >= 1
    assert np.isfinite(res.metrics["E_C"]) and not clean.crashed


def test_first_solve_failure_stops_the_car(oval, monkeypatch):
    mpc = MPC(oval)
    mpc.set_params({})
    orig = MPC._iterate
    monkeypatch.setattr(MPC, "_iterate", lambda self, X, U, x0: None)
    cmd = mpc.solve(np.array([0.0, 0.0, 0.0, 2.0, 0.0]))
    monkeypatch.setattr(MPC, "_iterate", orig)
    assert not cmd.ok and mpc.stats.failures == 1 and cmd.speed == 0.0
    assert mpc.solve(np.array([0.0, 0.0, 0.0, 2.0, 0.0])).ok
