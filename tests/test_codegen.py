"""The compiled inner loop: generated C for the MPC's QP data and the plant drives exactly as CasADi's virtual
machine does, builds once per configuration (two processes at once included) and falls back without a compiler."""

from __future__ import annotations

import os
import subprocess
import sys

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
