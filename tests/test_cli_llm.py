"""The language-model commands end to end, on the tiny model."""

import json
import subprocess
import sys

import pytest


def _rxr(*args, env=None):
    import os

    return subprocess.run([sys.executable, "-m", "robotxr1_cli", *args], capture_output=True, text=True, timeout=600,
                          env={**os.environ, **(env or {})})


@pytest.mark.slow
def test_init_tiny_then_quantize(tmp_path):
    out = tmp_path / "tiny"
    r = _rxr("init-tiny", "--out", str(out), "--layers", "2")
    assert r.returncode == 0, r.stderr
    assert "Qwen2" in r.stdout and "untrained" in r.stdout
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["model_type"] == "qwen2" and cfg["num_hidden_layers"] == 2 and cfg["hidden_size"] % 256 == 0
    r = _rxr("init-tiny", "--out", str(out))
    assert r.returncode == 1 and "--force" in r.stderr  # nothing overwritten without asking
    r = _rxr("init-tiny", "--out", str(tmp_path / "bad"), "--hidden-size", "300")
    assert r.returncode == 1 and "multiple of 256" in r.stderr
    r = _rxr("quantize", "--model", str(out), "--type", "q5_k_m", "--output", str(tmp_path / "t.gguf"))
    assert r.returncode == 0, r.stderr
    assert "tokenized identically" in r.stdout and (tmp_path / "t.gguf").is_file()


def test_ask_prints_parsed_parameters_and_drives(tiny_f16):
    r = _rxr("ask", "Drive at 2 m/s", "--model", str(tiny_f16), "--drive", "--track", "oval", "--show-prompt")
    assert r.returncode == 0, r.stderr
    assert "parsed parameters" in r.stdout and "Memories:" in r.stdout
    assert "E_V on oval (speed 2 m/s): default" in r.stdout


def test_ask_needs_a_language_model():
    r = _rxr("ask", "Drive", "--model", "default")
    assert r.returncode == 1 and "needs a language model" in r.stderr


@pytest.mark.slow
def test_eval_control_with_gguf_has_no_extraction_failures(tmp_path, tiny_f16, grand_tour):
    js, comp = tmp_path / "r.json", tmp_path / "c.jsonl"
    r = _rxr("eval-control", "--model", str(tiny_f16), "--track", "grand_tour", "--json", str(js),
             "--completions", str(comp), "--max-new-tokens", "300")
    assert r.returncode == 0, r.stderr
    rep = json.loads(js.read_text())
    assert rep["extraction_failures"] == 0 and len(rep["behaviours"]) == 4
    lines = [json.loads(x) for x in comp.read_text().splitlines()]
    assert len(lines) == 20 and all(x["params"] is not None and "<answer>" in x["completion"] for x in lines)
    assert {x["behaviour"] for x in lines} == {"centerline", "speed", "reverse", "smooth"}


def test_bench_inference_side_by_side(tmp_path, tiny_dir, tiny_f16):
    js = tmp_path / "b.json"
    r = _rxr("bench", "inference", "--model", str(tiny_dir), "--model", str(tiny_f16), "--limit", "1",
             "--new-tokens", "8", "--json", str(js))
    assert r.returncode == 0, r.stderr
    rows = json.loads(js.read_text())["models"]
    assert [x["backend"] for x in rows] == ["HFBackend", "GGUFBackend"]
    for x in rows:
        assert x["prompt_tok_s"] > 0 and x["gen_tok_s"] > 0 and x["peak_rss_mb"] > 0 and x["mean_prompt_tokens"] > 100
    assert rows[0]["gen_speedup_vs_first"] == 1.0
