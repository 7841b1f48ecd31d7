"""`make lint`'s type checker, with the project's own settings, catches the three kinds of error that once broke a command.

A probe module with one of each, written the way command bodies are (names imported inside an unannotated
function), is checked against the real package; the settings in pyproject.toml must flag all three.
"""

import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROBE = '''
def probe():
    from robotxr1_cli.datagen.decision import INSTRUCTIONS  # the name lives in datagen.labels
    from robotxr1_cli.env.tracks import load_track

    track = load_track("oval")
    print(track.no_such_attribute)
    load_track("oval", 1, 2, 3)
    return INSTRUCTIONS
'''


@pytest.mark.slow
def test_mypy_with_the_project_settings_flags_a_missing_name_an_attribute_and_a_signature(tmp_path):
    api = pytest.importorskip("mypy.api")
    probe = tmp_path / "probe_module.py"
    probe.write_text(PROBE)
    cache = REPO / ".mypy_cache"  # warm after `make lint`
    out, err, code = api.run(["--config-file", str(REPO / "pyproject.toml"), "--cache-dir", str(cache),
                              "--python-executable", sys.executable, str(probe)])
    assert code == 1, out + err
    assert 'has no attribute "INSTRUCTIONS"' in out
    assert 'has no attribute "no_such_attribute"' in out
    assert 'Too many arguments for "load_track"' in out


def test_the_type_checker_is_pinned_and_in_make_lint():
    pyproject = (REPO / "pyproject.toml").read_text()
    assert '"mypy==' in pyproject and "check_untyped_defs = true" in pyproject
    assert "$(BIN)/mypy" in (REPO / "Makefile").read_text()
