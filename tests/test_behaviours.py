import pytest

from robotxr1_cli.env.behaviours import BEHAVIOURS, guess_behaviour, load_set
from robotxr1_cli.errors import BadConfig, BadData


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


@pytest.mark.parametrize("text, expected", [
    ("Reverse the car", ("reverse", -1.0)),
    ("Slowly back the vehicle up", ("reverse", -1.0)),
    ("Drive smoothly at 2 m/s", ("speed", 2.0)),  # a number wins over the manner
    ("Travel at 2.9 meters per second", ("speed", 2.9)),
    ("Maintain low jerk", ("smooth", None)),
    ("Drive away as far as possible from the walls", ("centerline", None)),
])
def test_guess_behaviour(text, expected):
    assert guess_behaviour(text) == expected


def test_guess_behaviour_unknown_names_the_fix():
    with pytest.raises(BadConfig, match="--behaviour"):
        guess_behaviour("Do a barrel roll")
