"""The wheel carries everything rxr reads at run time, and runs outside the source tree."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    (whl,) = out.glob("robotxr1_cli-*.whl")
    return whl


def test_package_list_matches_the_source_tree():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(f.parent.relative_to(ROOT).parts) for f in (ROOT / "robotxr1_cli").rglob("__init__.py")}
    assert on_disk - listed == set(), "add these packages to pyproject.toml [tool.setuptools] packages"


@pytest.mark.slow
def test_wheel_holds_code_and_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    code = {str(f.relative_to(ROOT)) for f in (ROOT / "robotxr1_cli").rglob("*.py")}
    assert code - names == set()
    data = {f"robotxr1_cli/_data/{f.relative_to(ROOT)}" for d in ("tracks", "datasets", "rag")
            for f in (ROOT / d).rglob("*") if f.is_file()}
    assert data - names == set()
    assert "robotxr1_cli/env/sim/presets/nuc2.yaml" in names
    shipped = {str(f.relative_to(ROOT)) for f in (ROOT / "robotxr1_cli" / "drivers").rglob("*") if f.is_file()}
    assert "robotxr1_cli/drivers/smollm2-135m-driver/adapter_model.safetensors" in shipped and shipped - names == set()
    assert not any(n.startswith("tests/") or "__pycache__" in n for n in names)


@pytest.mark.slow
def test_installed_wheel_runs_from_any_directory(wheel, tmp_path):
    site = tmp_path / "site"
    p = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-2000:]
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "RXR_HOME": str(tmp_path / "home")}
    where = subprocess.run([sys.executable, "-c", "import robotxr1_cli.paths as p; print(p.__file__, p.TRACKS_DIR)"],
                           cwd=work, env=env, capture_output=True, text=True)
    mod, tracks = where.stdout.split()
    assert mod.startswith(str(site)) and tracks.startswith(str(site))  # the installed copy, not the checkout
    run = subprocess.run([sys.executable, "-m", "robotxr1_cli", "eval-control", "--model", "default", "--track", "oval",
                          "--workers", "1", "--json", "out.json"], cwd=work, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    rep = json.loads((work / "out.json").read_text())
    assert rep["track"] == "oval" and set(rep["behaviours"]) == {"centerline", "speed", "reverse", "smooth"}
