"""The package's import direction, read from the syntax tree (imports inside functions included).

Layers, lowest first; a module may import its own unit and units of lower
layers only, and no import may close a cycle:

    errors < paths, files, params, modelspec < env < llm < sources < datagen < eval < train < deploy < recipes < cli < __main__

``llm`` may read ``env.behaviours`` (plain prompt sets) and nothing else of
``env``: it never drives the car.
"""

import ast
import subprocess
import sys
import time
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "robotxr1_cli"
RANK = {"errors": 0, "paths": 1, "files": 1, "params": 1, "modelspec": 1, "env": 2, "llm": 3, "sources": 4, "datagen": 5,
        "eval": 6, "train": 7, "deploy": 8, "recipes": 9, "cli": 10, "__main__": 11, "__init__": 0}
LLM_MAY_READ_FROM_ENV = {"robotxr1_cli.env.behaviours"}


def _modules() -> dict[str, Path]:
    out = {}
    for f in PKG.rglob("*.py"):
        parts = f.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules imported anywhere in the file, resolved to the deepest module that exists."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        for n in names:
            if not n.startswith("robotxr1_cli"):
                continue
            while n not in modules and "." in n:
                n = n.rsplit(".", 1)[0]
            out.add(n)
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    g = {}
    for m, f in mods.items():
        parents = {".".join(m.split(".")[:i]) for i in range(1, m.count(".") + 1)}
        g[m] = {t for t in _imports(f, mods) if t != m and t not in parents}  # a package's __init__ is no edge
    return g


def test_every_module_has_a_layer():
    missing = sorted({_unit(m) for m in _modules()} - set(RANK))
    assert not missing, f"give these units a layer in RANK: {missing}"


def test_no_import_points_up_or_sideways():
    bad = []
    for m, targets in _graph().items():
        for t in targets:
            um, ut = _unit(m), _unit(t)
            if um == ut:
                continue
            if RANK[ut] >= RANK[um] and ut != "__init__":
                bad.append(f"{m} -> {t}")
            if um == "llm" and ut == "env" and t not in LLM_MAY_READ_FROM_ENV:
                bad.append(f"{m} -> {t} (llm reads only env.behaviours)")
    assert not bad, "imports against the layering:\n" + "\n".join(sorted(bad))


def test_no_import_cycle():
    g = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(g.get(m, ())):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_function_level_upward_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from robotxr1_cli.cli import app\n    return app\n")
    assert "robotxr1_cli.cli" in _imports(f, _modules())


def _loaded(imports: str, heavy: tuple[str, ...]) -> list[str]:
    code = f"import sys; {imports}; print(','.join(m for m in {heavy!r} if m in sys.modules))"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return [x for x in p.stdout.strip().split(",") if x]


def test_env_loads_no_language_model_stack():
    mods = [m for m in _modules() if _unit(m) == "env"]
    assert _loaded("; ".join(f"import {m}" for m in mods), ("torch", "transformers", "llama_cpp", "typer", "rich")) == []


@pytest.mark.parametrize("modules", [
    [m for m in _modules() if _unit(m) == "llm"],
    ["robotxr1_cli.datagen.chat", "robotxr1_cli.datagen.labels", "robotxr1_cli.env.behaviours"],
])
def test_language_model_layer_and_data_readers_load_no_casadi(modules):
    assert _loaded("; ".join(f"import {m}" for m in modules), ("casadi", "typer")) == []


def test_help_is_fast_and_skips_heavy_imports():
    assert _loaded("from robotxr1_cli.cli import app", ("casadi", "numpy", "torch")) == []
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "robotxr1_cli", "--help"], capture_output=True, text=True)
    assert p.returncode == 0 and "eval-control" in p.stdout
    # typically ~0.3 s; the bound is loose so a loaded CI box does not flake (bench, not test, measures speed)
    assert time.perf_counter() - t < 5.0
