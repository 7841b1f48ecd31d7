import subprocess
import sys
import time


def test_core_imports_no_torch_or_typer():
    code = (
        "import sys; import robotxr1_cli.env.sim.simulator, robotxr1_cli.env.mpc, robotxr1_cli.env.rollout, "
        "robotxr1_cli.eval.control, robotxr1_cli.env.behaviours, robotxr1_cli.env.tracks, robotxr1_cli.llm.parsing, "
        "robotxr1_cli.llm.grammar, robotxr1_cli.llm.prompts, robotxr1_cli.datagen.decision, robotxr1_cli.datagen.oracle, robotxr1_cli.llm.roles, "
        "robotxr1_cli.datagen.sft, robotxr1_cli.datagen.chat, robotxr1_cli.deploy.serve, robotxr1_cli.eval.decision, "
        "robotxr1_cli.llm.backends.gguf, robotxr1_cli.llm.backends.openai_http, robotxr1_cli.llm.backends; "
        "bad = [m for m in ('torch', 'typer', 'rich', 'transformers', 'matplotlib') if m in sys.modules]; "
        "print(','.join(bad)); sys.exit(1 if bad else 0)"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, f"core imported {p.stdout.strip()}"


def test_help_is_fast_and_skips_heavy_imports():
    code = "import sys; from robotxr1_cli.cli import app; print('casadi' in sys.modules, 'numpy' in sys.modules)"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.stdout.strip() == "False False"
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "robotxr1_cli", "--help"], capture_output=True, text=True)
    assert p.returncode == 0 and "eval-control" in p.stdout
    assert time.perf_counter() - t < 5.0  # generous for a loaded CI box; typically ~0.3 s
