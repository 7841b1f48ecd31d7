import math
import random
import sys

import pytest

from robotxr1_cli.llm.parsing import format_score, parse_decision, parse_mpc
from robotxr1_cli.params import BY_NAME, DEFAULTS, NAMES

# (completion, expected params or None, a substring expected among the changes or the error)
MPC_TABLE = [
    ("new_mpc_params = {'qv': 20, 'v_max': 3.5}", {"qv": 20.0, "v_max": 3.5}, None),
    ("<reasoning>x</reasoning><answer>new_mpc_params = {\"qn\": 0.0}</answer>", {"qn": 0.0}, None),
    ("new_mpc_params = {'q_alpha': 0, 'weight_qv': 15}", {"qalpha": 0.0, "qv": 15.0}, "alias 'q_alpha'"),
    ("new_mpc_params = {'QV': 3}", {"qv": 3.0}, "renamed 'QV'"),
    ("new_mpc_params = {'v_max': 50}", {"v_max": 12.0}, "clamped 'v_max' 50 -> 12"),
    ("new_mpc_params = {'a_min': 4}", {"a_min": 0.0}, "clamped 'a_min'"),
    ("new_mpc_params = {'qv': 1, 'foo': 2}", {"qv": 1.0}, "dropped unknown parameter 'foo'"),
    # upstream's names: boundary_inflation is the margin; qadv and the rate bounds are parameters this MPC lacks
    ("new_mpc_params = {'boundary_inflation': 0.8}", {"track_safety_margin": 0.8}, "alias 'boundary_inflation'"),
    ("new_mpc_params = {'qadv': 3, 'qn': 1}", {"qn": 1.0}, "upstream MPC parameter"),
    ("new_mpc_params = {\n 'v_max': 2.77,  # ~10 km/h\n 'qn': 4  # centre\n}", {"v_max": 2.77, "qn": 4.0}, None),
    ("new_mpc_params = {'ddelta_max': 0.5, 'dv_min': -1}", None, "no usable parameter"),
    ("new_mpc_params = {'qv': 1, 'qv': 2}", {"qv": 2.0}, "duplicate 'qv'"),
    ("new_mpc_params = {'qv': '7.5'}", {"qv": 7.5}, "quoted string"),
    ("new_mpc_params = {'qv': 1e3}", {"qv": 100.0}, "clamped"),
    ("new_mpc_params = {'qv': 1e999, 'qn': 3}", {"qn": 3.0}, "not finite"),
    ("new_mpc_params = {'qv': nan, 'qn': 3}", {"qn": 3.0}, "nan is not a usable number"),
    ("new_mpc_params = {'qv': {'x': 1}, 'qn': 3}", {"qn": 3.0}, "nested value"),
    ("new_mpc_params = {'qv': __import__('os').getcwd(), 'qn': 3}", {"qn": 3.0}, "not a literal"),
    ("new_mpc_params = {'qv': 4, 'qn': 5", {"qv": 4.0, "qn": 5.0}, "partial dict"),
    ("first new_mpc_params = {'qv': 1} then new_mpc_params = {'qv': 9}", {"qv": 9.0}, None),
    ("new_mpc_params = {'v_min': -2, 'v_max': -1}", {"v_min": -2.0, "v_max": -1.0}, None),
    ("new_mpc_params = {qv: 4}", {"qv": 4.0}, None),
    ("no dict here", None, "no 'new_mpc_params"),
    ("new_mpc_params = {}", None, "no usable parameter"),
    ("new_mpc_params = {'foo': 1}", None, "no usable parameter"),
    ("new_mpc_params = {'qv': 'fast'}", None, "no usable parameter"),
    ("new_mpc_params = {", None, "not closed"),
]


@pytest.mark.parametrize("text,expected,note", MPC_TABLE)
def test_mpc_parser_table(text, expected, note):
    r = parse_mpc(text)
    assert r.params == expected
    if note:
        assert any(note in c for c in r.changes) or (r.error and note in r.error), (r.changes, r.error)
    if expected is not None:
        assert r.ok and r.error is None


DECISION_TABLE = [
    ("<answer>Adhering to Human: True</answer>", True),
    ("<answer>Adhering to Human: False</answer>", False),
    ("reasoning says Adhering to Human: True but <answer>Adhering to Human: False</answer>", False),
    ("adhering to human: **true**", True),
    ("Adhering to Human True", True),
    ("<answer>Yes</answer>", None),
    ("", None),
]


@pytest.mark.parametrize("text,expected", DECISION_TABLE)
def test_decision_parser_table(text, expected):
    assert parse_decision(text).answer is expected


def test_format_score():
    assert format_score("<reasoning>a</reasoning><answer>b</answer>", ("reasoning", "answer")) == 1.0
    assert format_score("<reasoning>a</reasoning><answer>b", ("reasoning", "answer")) == 0.5
    assert format_score("<answer>x</answer><answer>y</answer>", ("reasoning", "answer")) == 0.0


def _hostile(rng: random.Random) -> str:
    names = list(NAMES) + ["q_alpha", "weight_qv", "foo", "__class__", "v_max'", ""]
    values = ["1", "-3.5", "1e309", "-1e309", "nan", "inf", "-inf", "'2'", "'x'", "None", "True", "[1, 2]",
              "{'a': {'b': 1}}", "__import__('os').system('echo pwned')", "(lambda: 1)()", "9" * 400, "0x1F", "1_000",
              "075", ".5", "5.", "--4", "1e", "\"3.0\"", "open('/etc/passwd').read()", "exec('x=1')", "{" * 50]
    parts = []
    for _ in range(rng.randint(0, 14)):
        k = rng.choice(names)
        q = rng.choice(["'", '"', ""])
        parts.append(f"{q}{k}{q}{rng.choice([':', ': ', '=', ''])}{rng.choice(values)}")
    body = rng.choice([", ", ",", " ", ";"]).join(parts)
    head = rng.choice(["new_mpc_params = {", "new_mpc_params={", "new_mpc_params: {", "<answer>new_mpc_params = {", "{", ""])
    tail = rng.choice(["}", "}</answer>", "", "}}", "}" * 30, ")"])
    noise = "".join(rng.choice("abc{}[]()'\":,=<>/\\ \n0123456789.-_") for _ in range(rng.randint(0, 80)))
    text = rng.choice([noise, ""]) + head + body + tail + rng.choice([noise, ""])
    if rng.random() < 0.2:  # truncated mid-way
        text = text[: rng.randint(0, len(text))]
    if rng.random() < 0.05:  # very long
        text = text * rng.randint(10, 200)
    return text


def test_parser_survives_10000_hostile_outputs():
    executed = []

    def hook(event, args):  # any compile/exec of code during parsing is a failure
        if armed and event in ("exec", "compile", "os.system", "subprocess.Popen", "open") and not (
                event == "open" and str(args[0]).endswith(".pyc")):
            executed.append((event, str(args[0])[:60]))

    armed = False
    sys.addaudithook(hook)
    rng = random.Random(1234)
    texts = [_hostile(rng) for _ in range(10_000)]
    ok = 0
    armed = True
    try:
        results = [parse_mpc(t) for t in texts]
        decisions = [parse_decision(t) for t in texts]
    finally:
        armed = False
    assert not executed, executed[:5]
    for r in results:
        if r.params is None:
            assert r.error
            continue
        ok += 1
        for k, v in r.params.items():
            assert k in BY_NAME
            assert isinstance(v, float) and math.isfinite(v)
            assert BY_NAME[k].low <= v <= BY_NAME[k].high
    assert 1000 < ok < 10_000  # the generator produces both usable and unusable answers
    assert all(d.answer in (True, False, None) for d in decisions)


def test_parser_never_raises_on_non_text():
    assert parse_mpc(None).params is None  # type: ignore[arg-type]
    assert parse_decision(b"x").answer is None  # type: ignore[arg-type]


def test_defaults_are_inside_ranges():
    for k, v in DEFAULTS.items():
        assert BY_NAME[k].low <= v <= BY_NAME[k].high
