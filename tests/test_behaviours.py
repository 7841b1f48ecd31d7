import numpy as np
import pytest

from robotxr1_cli.behaviours import BEHAVIOURS, load_set, metrics, rmse
from robotxr1_cli.errors import BadData
from robotxr1_cli.sim.simulator import COL, FIELDS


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


def test_behaviour_sets():
    ev = load_set("B'")
    assert len(ev) == 20
    for b in BEHAVIOURS:
        assert sum(p.behaviour == b for p in ev) == 5
    speeds = [p.reference for p in ev if p.behaviour == "speed"]
    assert speeds == [3.5, 2.2, 1.25, 2.9, 4.5]
    assert any("Adjsut" in p.prompt for p in ev)  # the original typo is kept
    tr = load_set("B")
    assert [p.metric for p in tr] == ["E_C", "E_V", "E_R", "E_S"] and tr[1].reference == 1.83


def test_bad_set_file(tmp_path):
    f = tmp_path / "x.json"
    f.write_text('{"prompts": [{"behaviour": "fly", "metric": "E_C", "reference": 0, "prompt": "up"}]}')
    with pytest.raises(BadData, match="behaviour 'fly'"):
        load_set(str(f))
