import subprocess
import sys
import time


def test_core_imports_no_torch_or_typer():
    code = (
        "import sys; import robotxr1_cli.sim.simulator, robotxr1_cli.control.mpc, robotxr1_cli.rollout, "
        "robotxr1_cli.evaluate, robotxr1_cli.behaviours, robotxr1_cli.tracks, robotxr1_cli.parsing, "
        "robotxr1_cli.grammar, robotxr1_cli.prompts, robotxr1_cli.decision, robotxr1_cli.oracle, robotxr1_cli.llm, "
        "robotxr1_cli.sft_data, robotxr1_cli.chatdata, robotxr1_cli.serve, robotxr1_cli.evaluate_decision, "
        "robotxr1_cli.backends.gguf, robotxr1_cli.backends.openai_http, robotxr1_cli.backends; "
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
