"""`rxr bench inference`: prompt and generation throughput, latency and peak memory per model.

Each model runs in its own spawned process, so its peak resident memory is
its own. Prompts are the real MPC-role prompts (B' instructions with five
retrieved memories). For every prompt the benchmark times one generated
token (the prefill: prompt tokens/s, time to first token) and then a fixed
number of tokens with end-of-sequence suppressed (generation tokens/s from
the difference), and the full latency.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import resource
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from robotxr1_cli.env.behaviours import load_set
from robotxr1_cli.llm.backends import BackendOptions, GenConfig, load_backend
from robotxr1_cli.llm.rag import retriever_for
from robotxr1_cli.llm.roles import mpc_prompts


def _peak_rss_mb() -> float:
    """This process's peak resident memory: VmHWM (reset by exec, unlike ru_maxrss, which a spawned child inherits)."""
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    div = 1024 * 1024 if sys.platform == "darwin" else 1024  # bytes on macOS, KiB on Linux
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / div


def _bench_one(spec: str, msgs: list, new_tokens: int, threads: int | None) -> dict:
    if threads:
        os.environ["OMP_NUM_THREADS"] = str(threads)

    rss0 = _peak_rss_mb()
    t = time.perf_counter()
    backend = load_backend(spec, BackendOptions(grammar=False))
    if threads and hasattr(backend, "model"):
        import torch

        torch.set_num_threads(threads)
    load_s = time.perf_counter() - t
    gen = getattr(backend, "bench_generate", None)
    if gen is None:  # a remote server: EOS cannot be suppressed; time what it returns
        def gen(m, n):
            return backend.generate([m], GenConfig(max_new_tokens=n))[0]
    gen(msgs[0], 4)  # warm-up
    rows = []
    for m in msgs:
        g1 = gen(m, 1)
        gn = gen(m, new_tokens)
        rows.append({"prompt_tokens": g1.prompt_tokens, "ttft": g1.seconds, "total": gn.seconds,
                     "generated": gn.completion_tokens})
    backend.close()
    pt = sum(r["prompt_tokens"] for r in rows)
    ttft = sum(r["ttft"] for r in rows)
    dec_tok = sum(max(r["generated"] - 1, 0) for r in rows)
    dec_s = sum(max(r["total"] - r["ttft"], 1e-9) for r in rows)
    return {
        "model": spec, "backend": type(backend).__name__, "prompts": len(rows), "new_tokens": new_tokens,
        "mean_prompt_tokens": round(pt / len(rows), 1),
        "prompt_tok_s": round(pt / ttft, 1),
        "gen_tok_s": round(dec_tok / dec_s, 1) if dec_tok else None,
        "ttft_s": round(ttft / len(rows), 4),
        "latency_s": round(statistics.mean(r["total"] for r in rows), 4),
        "load_s": round(load_s, 2),
        "peak_rss_mb": round(_peak_rss_mb(), 1),
        "peak_rss_delta_mb": round(_peak_rss_mb() - rss0, 1),
        "threads": threads or os.cpu_count(),
    }


def bench_inference(specs: list[str], n_prompts: int = 5, new_tokens: int = 64, rag_k: int = 5,
                    threads: int | None = None, progress=None) -> dict:
    # prompts (with retrieval) are built here, so a child holds only its model, not the embedder
    """Prompt and generation tokens/s, latency and peak memory of each model on the first ``n_prompts`` B' prompts.

    Each model runs in its own spawned process; speed and latency are also given relative to the first model.
    """
    retriever = retriever_for("mpc", rag_k)
    msgs = mpc_prompts([p.prompt for p in load_set("B'")][:n_prompts], retriever, rag_k)
    rows = []
    ctx = mp.get_context("spawn")
    for i, spec in enumerate(specs):
        with ProcessPoolExecutor(1, mp_context=ctx) as ex:
            rows.append(ex.submit(_bench_one, spec, msgs, new_tokens, threads).result())
        if progress:
            progress(i + 1, len(specs))
    base = rows[0]
    for r in rows:
        r["gen_speedup_vs_first"] = round(r["gen_tok_s"] / base["gen_tok_s"], 2) if r["gen_tok_s"] and base["gen_tok_s"] else None
        r["latency_ratio_vs_first"] = round(r["latency_s"] / base["latency_s"], 3)
    return {"models": rows, "threads": threads, "new_tokens": new_tokens, "prompts": n_prompts}
