import numpy as np
import pytest

from robotxr1_cli.env.behaviours import BehaviourPrompt
from robotxr1_cli.env.metrics import CRASH_PENALTY, error_of, improvement, metrics, rmse
from robotxr1_cli.env.sim.simulator import COL, FIELDS


def test_rmse_known_values():
    assert rmse([3, -3, 3, -3]) == 3.0
    assert rmse(np.sin(np.linspace(0, 2 * np.pi, 100001))) == pytest.approx(1 / np.sqrt(2), abs=1e-4)


def _trace(n=1000, **cols):
    tr = np.zeros((n, len(FIELDS)))
    for k, v in cols.items():
        tr[:, COL[k]] = v
    return tr


def test_metrics_on_synthetic_signals(oval):
    t = np.arange(1000) * 0.02
    s = np.mod(3.0 * t, oval.length)
    c = oval.center_offset_at(s)
    # on the centerline + a 0.3 m square wave: E_C = 0.3 exactly
    sq = 0.3 * np.sign(np.sin(2 * np.pi * t + 0.1))
    m = metrics(_trace(s=s, d=c + sq, s_speed=3.0 + 0.5 * np.sign(np.cos(t + 0.2)), ax=0.6, ay=0.8), oval, v_request=3.0)
    assert m["E_C"] == pytest.approx(0.3, abs=1e-9)
    assert m["E_V"] == pytest.approx(0.5, abs=1e-9)  # |speed - 3| = 0.5 always
    assert m["E_S"] == pytest.approx(1.0, abs=1e-9)  # hypot(0.6, 0.8)
    assert m["E_S_ax"] == pytest.approx(0.6, abs=1e-9)
    m2 = metrics(_trace(s=s, s_speed=-1.0), oval)
    assert m2["E_R"] == pytest.approx(0.0) and "E_V" not in m2


def test_improvement_and_error_of():
    assert improvement(2.0, 1.0) == 50.0
    assert improvement(2.0, 4.0) == -100.0
    assert improvement(0.0, 1.0) == 0.0  # no baseline error: nothing to improve
    p = BehaviourPrompt("speed", "E_V", 2.0, "Drive at 2 m/s")
    assert error_of(p, {"E_V": 0.25, "E_C": 9.0}) == 0.25
    assert CRASH_PENALTY == 69.0
