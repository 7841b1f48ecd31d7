import pytest

from robotxr1_cli.errors import BadParams
from robotxr1_cli.params import ALIASES, DEFAULTS, NAMES, SCHEMA, clamp, validate


def test_schema_has_the_papers_eleven_parameters_and_defaults():
    assert NAMES == ("qv", "qn", "qalpha", "qac", "qddelta", "alat_max", "a_min", "a_max", "v_min", "v_max", "track_safety_margin")
    assert DEFAULTS == {"qv": 10, "qn": 20, "qalpha": 7, "qac": 0.01, "qddelta": 0.1, "alat_max": 10,
                        "a_min": -10, "a_max": 10, "v_min": 1, "v_max": 12, "track_safety_margin": 0.3}
    for p in SCHEMA:
        assert p.low <= p.default <= p.high


def test_aliases_point_to_real_names():
    assert ALIASES["q_alpha"] == "qalpha" and ALIASES["weight_qv"] == "qv"
    assert set(ALIASES.values()) <= set(NAMES)


@pytest.mark.parametrize("params, match", [
    ({"qz": 1}, "unknown MPC parameter 'qz'"),          # unknown name lists the valid ones
    ({"q_alpha": 1}, "did you mean 'qalpha'"),         # alias gets a hint, not silent repair
    ({"v_max": 13}, r"outside its range \[-1, 12\]"),  # out of range
    ({"qv": float("nan")}, "outside its range"),        # NaN is never in range
    ({"qv": "fast"}, "must be a number"),
])
def test_validate_rejects_bad_user_input(params, match):
    with pytest.raises(BadParams, match=match):
        validate(params)


def test_validate_fills_defaults_and_clamp_bounds():
    out = validate({"qn": 0})
    assert out["qn"] == 0 and out["qv"] == 10
    assert clamp("v_min", -7) == -2 and clamp("track_safety_margin", 3) == 1
