"""Commands around the language model: init-tiny, quantize, ask, serve."""

from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli import llm_opts as lo
from robotxr1_cli.cli.console import console, err_console


def init_tiny(
    out: Path = typer.Option(Path("models/tiny"), "--out", help="Folder for the model (a normal Hugging Face model folder)."),
    hidden_size: int = typer.Option(256, "--hidden-size", help="Width (multiple of 256)."),
    intermediate_size: int = typer.Option(768, "--intermediate-size", help="MLP width (multiple of 256)."),
    layers: int = typer.Option(4, "--layers", help="Transformer blocks."),
    heads: int = typer.Option(4, "--heads", help="Attention heads."),
    kv_heads: int = typer.Option(2, "--kv-heads", help="Key/value heads (grouped-query attention)."),
    vocab_size: int = typer.Option(4096, "--vocab-size", help="Upper bound of the BPE vocabulary."),
    seed: int = typer.Option(0, "--seed"),
    force: bool = typer.Option(False, "--force", help="Overwrite a non-empty --out."),
):
    """Build a tiny untrained Qwen2 model and a BPE tokenizer trained on rxr's own prompts (offline, seconds).

    Every pipeline stage runs on it for real: sft, grpo-*, quantize, eval-*, serve. Real Qwen2.5 models use the
    same commands on a GPU.
    """
    from robotxr1_cli.llm.tiny import TinySpec, build_tiny

    spec = TinySpec(hidden_size=hidden_size, intermediate_size=intermediate_size, num_hidden_layers=layers,
                    num_attention_heads=heads, num_key_value_heads=kv_heads, vocab_size=vocab_size, seed=seed)
    with console.status("training the tokenizer and writing the model"):
        info = build_tiny(out, spec, force=force)
    console.print(f"wrote {info['out']}: Qwen2, {info['parameters'] / 1e6:.2f} M parameters, {info['layers']} layers, "
                  f"hidden {info['hidden_size']}, vocabulary {info['vocab_size']} (BPE on {info['corpus_texts']} texts); untrained")


def quantize(
    model: str = typer.Option(..., "--model", help="Hugging Face model folder (Qwen2/Qwen2.5 or Llama, e.g. SmolLM2), hub id or "
                               "alias (smollm2-135m offline)."),
    out: Path = typer.Option(..., "--output", help="Output FILE.gguf."),
    qtype: str = typer.Option("q5_k_m", "--type", help="f32, f16, q8_0, q6_k, q5_k_m or q4_k_m."),
    adapter: str = lo.ADAPTER,
    check: bool = typer.Option(True, "--check/--no-check", help="Compare the GGUF's tokenizer and greedy tokens with the HF model."),
    force: bool = typer.Option(False, "--force", help="Overwrite --out."),
):
    """Merge a LoRA adapter, convert to GGUF (qwen2 or llama) and quantize with llama.cpp; then check the result."""
    from robotxr1_cli.deploy.quantize import run_quantize

    with console.status(f"converting {model} to {qtype}"):
        info = run_quantize(model, out, qtype, adapter=adapter, check=check, force=force)
    console.print(f"wrote {info['out']}: {qtype}, {info['bytes'] / 1e6:.2f} MB, {info['tensors']} tensors, "
                  f"{info['parameters'] / 1e6:.2f} M parameters, {info['seconds']:.1f} s")
    c = info.get("check")
    if c:
        tok_ok = c["tokenizer_mismatches"] == 0
        console.print(f"tokenizer: {c['tokenizer_strings'] - c['tokenizer_mismatches']}/{c['tokenizer_strings']} strings "
                      f"tokenized identically" + ("" if tok_ok else " [yellow](mismatches)[/]"))
        same = c["greedy_equal"] == c["greedy_tokens"]
        console.print(f"greedy tokens vs HF: {c['greedy_equal']}/{c['greedy_tokens']} equal"
                      + ("" if same else f" [yellow](first divergence at token {c['first_divergence']}; "
                                         f"{'expected for quantized weights' if qtype not in ('f32', 'f16') else 'unexpected for ' + qtype})[/]"))


def _print_answer(rec: dict, show_prompt: bool) -> None:
    from rich.panel import Panel
    from rich.table import Table

    if show_prompt:
        for m in rec["messages"]:
            console.print(Panel(m["content"], title=m["role"], expand=False))
    console.print(Panel(rec["completion"] or "(empty)", title="completion", expand=False))
    if rec["params"] is None:
        err_console.print(f"[bold red]extraction failure:[/] {rec['error']}")
        return
    t = Table(title="parsed parameters")
    t.add_column("name")
    t.add_column("value", justify="right")
    t.add_column("default", justify="right")
    from robotxr1_cli.params import DEFAULTS

    for k, v in rec["params"].items():
        t.add_row(k, f"{v:g}", f"{DEFAULTS[k]:g}")
    console.print(t)
    for c in rec["changes"]:
        console.print(f"[yellow]parser:[/] {c}")


def ask(
    instruction: str = typer.Argument(..., help="A driving instruction, e.g. 'Drive smoothly'."),
    model: str = typer.Option(..., "--model", help=lo.MODEL_HELP),
    drive: bool = typer.Option(False, "--drive", help="Also roll the parameters out and print the metric."),
    track: str = typer.Option("grand_tour", "--track", help="Track for --drive."),
    behaviour: str = typer.Option(None, "--behaviour", help="Metric for --drive: centerline, speed, reverse or smooth (default: guessed from the words)."),
    speed: float = typer.Option(None, "--speed", help="Requested speed for the speed metric (default: the number in the instruction)."),
    show_prompt: bool = typer.Option(False, "--show-prompt", help="Print the prompt (with the retrieved memories)."),
    adapter: str = lo.ADAPTER, rag_k: int = lo.RAG_K, rag_dir: str = lo.RAG_DIR, max_new_tokens: int = lo.MAX_NEW,
    temperature: float = lo.TEMPERATURE, no_grammar: bool = lo.NO_GRAMMAR, device: str = lo.DEVICE,
    dtype: str = lo.DTYPE, timeout: float = lo.TIMEOUT,
):
    """Ask a model for MPC parameters for one instruction; print its answer and what the parser made of it."""
    from robotxr1_cli.llm.backends import load_backend
    from robotxr1_cli.llm.roles import MPCTuner
    from robotxr1_cli.modelspec import require_llm

    require_llm(model, "rxr ask")
    opts = lo.make_options(adapter, rag_k, rag_dir, max_new_tokens, temperature, no_grammar, device, dtype, timeout)
    with console.status(f"loading {model}"):
        tuner = MPCTuner(load_backend(model, opts), opts)
    with console.status("generating"):
        rec = tuner.ask(instruction)
    _print_answer(rec, show_prompt)
    console.print(f"{rec['prompt_tokens']} prompt tokens, {rec['completion_tokens']} generated, {rec['seconds']:.2f} s")
    if drive and rec["params"] is not None:
        from robotxr1_cli.eval.drive import behaviour_prompt, score_instruction

        prompt = behaviour_prompt(instruction, behaviour, speed)
        with console.status("rolling out (default and proposed parameters)"):
            sc = score_instruction(rec["params"], prompt, track)
        b = prompt.behaviour
        console.print(f"[bold]{prompt.metric}[/] on {track} ({b}{'' if b != 'speed' else f' {prompt.reference:g} m/s'}): "
                      f"default {sc.baseline:.3f} -> model {sc.error:.3f}  ({sc.improvement_pct:+.1f} %)"
                      + ("  [red]crashed[/]" if sc.result.crashed else ""))


def serve(
    model: str = typer.Option(..., "--model", help="FILE.gguf or a Hugging Face model folder / hub id."),
    host: str = typer.Option("127.0.0.1", "--host"),
    port: int = typer.Option(8000, "--port"),
    name: str = typer.Option(None, "--name", help="Model name the server answers to (default: the model's)."),
    role: str = typer.Option(None, "--role", help="GGUF: constrain every answer with the mpc or decision grammar (0 extraction failures for clients)."),
    api_key: str = typer.Option(None, "--api-key", envvar="RXR_SERVE_API_KEY", show_envvar=True,
                                help="Require 'Authorization: Bearer KEY' (never logged)."),
    max_queue: int = typer.Option(16, "--max-queue", help="Requests admitted at once (running and waiting); beyond it 503 with Retry-After."),
    verify: str = typer.Option(None, "--twin-track", help="TRACK: check each answer's MPC parameters on the digital twin of this track (one lap from the training start) and return the verdict as 'rxr_verdict'."),
    adapter: str = lo.ADAPTER, device: str = lo.DEVICE, dtype: str = lo.DTYPE,
):
    """Serve a model on an OpenAI-compatible API (POST /v1/chat/completions), e.g. for openai:NAME@http://HOST:PORT/v1."""
    from robotxr1_cli.deploy.serve import TwinVerifier, close_backend, is_loopback, make_server, stop_on_signals
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.llm.backends import load_backend
    from robotxr1_cli.llm.roles import LLMOptions
    from robotxr1_cli.modelspec import require_llm

    require_llm(model, "rxr serve", kinds=("gguf", "hf"))
    if role not in (None, "mpc", "decision"):
        raise BadConfig(f"unknown --role '{role}'; use mpc or decision")
    if max_queue < 1:
        raise BadConfig(f"--max-queue must be at least 1, got {max_queue}")
    if not api_key and not is_loopback(host):
        err_console.print(f"[yellow]warning:[/] serving on {host} without --api-key: anyone who reaches this address "
                          "can use the model")
    verifier = TwinVerifier(verify) if verify else None  # a bad track fails before the model loads
    backend = load_backend(model, LLMOptions(adapter=adapter, device=device, dtype=dtype, rag_k=0))
    srv = make_server(backend, host, port, served_name=name, role=role, api_key=api_key, max_queue=max_queue,
                      verifier=verifier)
    console.print(f"serving {name or backend.name} on http://{host}:{srv.server_address[1]}/v1"
                  + (f", answers constrained to the {role} grammar" if role else "")
                  + (", API key required" if api_key else "")
                  + (f", answers checked on the {verify} twin" if verify else "") + "  (Ctrl-C stops)")
    stop_on_signals()
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        srv.server_close()
        close_backend(srv, backend)
