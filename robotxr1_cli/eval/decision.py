"""eval-decision: accuracy of a judge model per instruction and overall (the paper's decision table).

Every window is paired with all eight instructions; a case is correct when
the parsed True/False equals the rule label. Unparseable answers count as
wrong (and are counted as extraction failures), as in the paper.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Sequence

from robotxr1_cli.datagen.labels import INSTRUCTIONS, cases
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.llm.roles import DecisionJudge


def run_eval_decision(judge, windows: list[dict], progress=None) -> dict:
    """The judge's accuracy (%) on each window paired with all eight instructions, overall and per instruction.

    An unparsed answer counts as wrong and as an extraction failure; the always-False baseline is reported beside it.
    """
    t0 = time.perf_counter()
    cs = cases(windows)
    answers = judge.judge_many([(text, w) for _, text, w, _ in cs], progress=progress)
    per = {}
    for k, text in INSTRUCTIONS.items():
        rows = [(a, lab) for (kk, _, _, lab), a in zip(cs, answers) if kk == k]
        per[k] = {"instruction": text, "cases": len(rows),
                  "accuracy_pct": 100.0 * sum(a is not None and a == lab for a, lab in rows) / max(len(rows), 1),
                  "true": sum(lab for _, lab in rows), "false": sum(not lab for _, lab in rows),
                  "failures": sum(a is None for a, _ in rows)}
    correct = sum(a is not None and a == lab for (_, _, _, lab), a in zip(cs, answers))
    return {"model": judge.name, "windows": len(windows), "cases": len(cs),
            "accuracy_pct": 100.0 * correct / max(len(cs), 1),
            "extraction_failures": sum(a is None for a in answers),
            "always_false_baseline_pct": 100.0 * sum(not lab for *_, lab in cs) / max(len(cs), 1),
            "per_instruction": per, "wall_seconds": round(time.perf_counter() - t0, 2)}


# --- several judges side by side -------------------------------------------------------------------------------
# N processes with a share of the cores each, in place of one process with all of them. For a model this small
# llama.cpp's threads scale poorly, so processes can do better on many cores; on 2 cores the gain was 6 %
# (docs/language-model.md).

_WORKER: dict = {}
CHUNK_WINDOWS = 4  # windows per task: a window's eight cases stay together (they share its prompt prefix)


def _init_judge(spec: str, opts, threads: int, env: dict[str, str], owner: int) -> None:
    from robotxr1_cli.env.pool import adopt_env, exit_with_parent

    exit_with_parent(owner)  # a judge never outlives the process that owns it
    adopt_env(env)
    os.environ["RXR_THREADS"] = os.environ["OMP_NUM_THREADS"] = str(threads)
    if "torch" in sys.modules:  # already imported (by what the forkserver preloaded): its pool is sized now
        sys.modules["torch"].set_num_threads(threads)
    _WORKER.clear()
    _WORKER["spec"], _WORKER["opts"] = spec, opts


def _judge_chunk(chunk: list[tuple[str, dict]]) -> tuple[str, list[bool | None], list[dict]]:
    if "judge" not in _WORKER:  # loaded on the first task, so a load error reaches the owner as itself
        from robotxr1_cli.llm.backends import load_backend

        _WORKER["judge"] = DecisionJudge(load_backend(_WORKER["spec"], _WORKER["opts"]), _WORKER["opts"])
    judge = _WORKER["judge"]
    n = len(judge.records)
    answers = judge.judge_many(chunk)
    return judge.name, answers, judge.records[n:]


class ParallelJudge:
    """``DecisionJudge.judge_many`` over ``workers`` processes, each with its own copy of the model ``spec`` names
    and ``threads`` threads (default: ``RXR_THREADS`` or every core, shared out). Answers and records keep the order
    of the cases, and a window's cases go to one worker together, in order, as a single judge would take them:
    greedy answers (temperature 0) are those of one process. Use it as a context manager (or call ``close``) so
    the workers stop."""

    def __init__(self, spec: str, opts, workers: int, threads: int | None = None):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from robotxr1_cli.env.pool import rxr_env
        from robotxr1_cli.llm.backends.gguf import llm_threads

        if workers < 2:
            raise BadConfig(f"ParallelJudge needs at least 2 workers, got {workers}; use DecisionJudge for one")
        threads = threads or max(1, llm_threads() // workers)
        self.name = spec
        self.records: list[dict] = []
        # never fork: the owner may run threads (a progress bar's, torch's) that a forked child would inherit mid-lock
        ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
        self._ex = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_judge,
                                       initargs=(spec, opts, threads, rxr_env(), os.getpid()))

    def judge_many(self, cases: Sequence[tuple[str, dict]], progress=None) -> list[bool | None]:
        """True or False per (instruction, window) case, None where nothing parsed (see ``DecisionJudge``)."""
        from concurrent.futures import as_completed
        from itertools import groupby

        # a window's consecutive cases stay together; a task takes CHUNK_WINDOWS windows
        by_window = [list(g) for _, g in groupby(cases, key=lambda c: id(c[1]))]
        chunks = [sum(by_window[i:i + CHUNK_WINDOWS], []) for i in range(0, len(by_window), CHUNK_WINDOWS)]
        futures = {self._ex.submit(_judge_chunk, ch): i for i, ch in enumerate(chunks)}
        results: list = [None] * len(chunks)
        done = 0
        for f in as_completed(futures):  # on an error, close() cancels what has not started
            results[futures[f]] = f.result()
            done += len(chunks[futures[f]])
            if progress:
                progress(done, len(cases))
        answers: list[bool | None] = []
        for name, a, recs in results:
            self.name = name
            answers += a
            self.records += recs
        return answers

    def pids(self) -> list[int]:
        """The worker processes' ids (they start with the first cases)."""
        return sorted(self._ex._processes or {})  # the standard library's only record of them (as RolloutPool)

    def close(self) -> None:
        self._ex.shutdown(cancel_futures=True)

    def __enter__(self) -> ParallelJudge:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
