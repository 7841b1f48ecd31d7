from __future__ import annotations

import math
from pathlib import Path

import typer

from robotxr1_cli.cli import llm_opts as lo
from robotxr1_cli.cli.console import console, progress_bar, say_oracle
from robotxr1_cli.paths import TEST_WINDOWS


def eval_control(
    model: str = typer.Option("default", "--model", help=lo.MODEL_HELP),
    track: str = typer.Option("grand_tour", "--track", help="Track to drive (B' prompts on grand_tour, B on circle)."),
    prompts: str = typer.Option(None, "--prompts", help="Behaviour set: B, B' or a JSON file (default: by track)."),
    workers: int = typer.Option(None, "--workers", help="Rollout worker processes (default: all cores)."),
    json_out: Path = typer.Option(None, "--json", help="Write the full report as JSON."),
    csv_out: Path = typer.Option(None, "--csv", help="Write one row per prompt as CSV."),
    plot: Path = typer.Option(None, "--plot", help="Folder for one PNG per behaviour."),
    show_prompts: bool = typer.Option(False, "--per-prompt", help="Also print one row per prompt."),
    completions: Path = typer.Option(None, "--completions", help="JSONL of every completion (language models; default: runs/eval_control/MODEL.completions.jsonl)."),
    protocol: str = typer.Option("paper", "--protocol", help="paper: upstream's test (standstill at the raceline's first point, the second lap scored, reverse over 50 s, a wall contact halts the car and the drive goes on; 120 s timeout). train: the training reward's rollouts (settle 5 s, 1000 samples, a crash scores 69)."),
    verify: bool = typer.Option(False, "--verify", help="Also check every answer on the digital twin (one lap from the protocol's start) and report, beside the model's own row, the result when rejected answers keep the default parameters (with --answers: wall hits with the twin, per instruction)."),
    twin_min_speed: float = typer.Option(None, "--twin-min-speed", help="With --verify: the twin rejects an answer to a forward instruction (centerline, speed, smooth) whose car averages less than this many m/s over the check, or less than half the speed asked for where that is lower (default 0.25, chosen on validation answers; 0 turns the rule off)."),
    retry: int = typer.Option(0, "--retry", help="With --verify: ask again, up to N times, for each answer the twin rejects, with its reason in the prompt (as deploy-chat --retry does); the first answer it accepts drives, one rejected every time keeps the defaults. Reported beside the twin's row."),
    answers: Path = typer.Option(None, "--answers", help="Drive a file of answers instead of asking a model: ShareGPT JSON (e.g. upstream's GPT-4o set) or rxr chat JSONL; prints wall hits per instruction."),
    adapter: str = lo.ADAPTER, rag_k: int = lo.RAG_K, rag_dir: str = lo.RAG_DIR, max_new_tokens: int = lo.MAX_NEW,
    temperature: float = lo.TEMPERATURE, no_grammar: bool = lo.NO_GRAMMAR, device: str = lo.DEVICE,
    dtype: str = lo.DTYPE, timeout: float = lo.TIMEOUT,
):
    """Control adaptability (the paper's Table 2): each prompt's parameters, rolled out and compared with the default MPC.

    A language model answers every prompt (with retrieved memories); its answers are parsed, rolled out under the
    standard protocol, and scored against the default parameters. Unparseable answers count as extraction failures.
    """
    from robotxr1_cli.env.families import ensure
    from robotxr1_cli.env.tracks import load_track
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.eval.control import EvalControlConfig, run_eval_control

    ensure([track])  # a generated family's track (mixed-3) is written on first use

    from robotxr1_cli.sources import is_llm_spec

    if retry < 0:
        raise BadConfig(f"--retry must be 0 or more, got {retry}")
    if retry and (answers is not None or not is_llm_spec(model)):
        raise BadConfig("--retry asks the model again with the twin's reason; --answers, replay: and the fixed "
                        "sources hold only the first answers, so pass a language model")
    if twin_min_speed is not None and not verify:
        raise BadConfig("--twin-min-speed sets the twin's stall rule; add --verify to check answers on the twin")
    if twin_min_speed is not None and not (math.isfinite(twin_min_speed) and twin_min_speed >= 0):
        raise BadConfig(f"--twin-min-speed must be 0 (off) or a positive speed in m/s, got {twin_min_speed}")
    if answers is not None:
        if model != "default":
            raise BadConfig("pass --answers FILE or --model, not both: --answers drives the file's own answers")
        return _drive_answers(answers, track, workers, json_out, csv_out, protocol, verify, twin_min_speed)
    from robotxr1_cli.files import write_csv, write_json
    from robotxr1_cli.llm.roles import MPCTuner, write_records
    from robotxr1_cli.sources import OracleParams, resolve_source

    cfg = EvalControlConfig(model=model, track=track, prompts=prompts, workers=workers, protocol=protocol, verify=verify,
                            twin_min_speed=twin_min_speed, retries=retry)
    opts = lo.make_options(adapter, rag_k, rag_dir, max_new_tokens, temperature, no_grammar, device, dtype, timeout)
    trk = load_track(cfg.track)  # fail fast on a bad --track before loading a model
    with console.status(f"loading {model}"):
        backend = resolve_source(cfg.model, opts, track=cfg.track)
    if isinstance(backend, OracleParams):
        say_oracle(backend)
    with progress_bar("rollouts", total=1) as bar:
        report = run_eval_control(cfg, backend, keep_traces=plot is not None,
                                  progress=lambda n, t: bar.advance_to(n, t, "rollouts"),
                                  gen_progress=lambda n, t: bar.advance_to(n, t, "generating"))
    _print_report(report, show_prompts)
    if isinstance(backend, MPCTuner):
        path = completions or Path("runs/eval_control") / f"{lo.model_slug(model)}.{cfg.track}{'.no-grammar' if no_grammar else ''}.completions.jsonl"
        write_records(path, backend.records)
        console.print(f"wrote {path} ({len(backend.records)} completions)")
    if json_out:
        write_json(json_out, report.to_json())
        console.print(f"wrote {json_out}")
    if csv_out:
        write_csv(csv_out, [p.row() for p in report.prompts])
        console.print(f"wrote {csv_out}")
    if plot:
        from robotxr1_cli.eval.plots import plot_eval

        for p in plot_eval(report, trk, plot):
            console.print(f"wrote {p}")


def _drive_answers(path: Path, track: str, workers: int | None, json_out: Path | None, csv_out: Path | None,
                   protocol: str, verify: bool = False, twin_min_speed: float | None = None) -> None:
    from rich.table import Table

    from robotxr1_cli.env.tracks import load_track
    from robotxr1_cli.eval.answers import drive_answers
    from robotxr1_cli.files import write_csv, write_json

    load_track(track)  # fail fast on a bad --track before reading the file
    with progress_bar("rollouts", total=1) as bar:
        rep = drive_answers(path, track, workers, progress=lambda n, t: bar.advance_to(n, t, "rollouts"),
                            protocol=protocol, verify=verify, twin_min_speed=twin_min_speed)
    t = Table(title=f"{rep['answers']} answers from {path.name} on {track} ({rep['protocol']} protocol)")
    cols = ["instruction", "behaviour", "answers", "parsed", "wall hits", "contacts", "mean improvement %"]
    cols += ["rejected by twin", "wall hits with twin"] if verify else []
    for col in cols:
        t.add_column(col, justify="left" if col in ("instruction", "behaviour") else "right", overflow="fold")
    for r in rep["per_instruction"]:
        cells = [r["instruction"], r["behaviour"] or "-", str(r["answers"]), str(r["parsed"]),
                 (f"[red]{r['wall_hits']}[/]" if r["wall_hits"] else "0"), str(r["contacts"]),
                 _fmt(r["mean_improvement_pct"], "+.1f")]
        if verify:
            cells += [str(r["rejected"]), f"[red]{r['wall_hits_with_twin']}[/]" if r["wall_hits_with_twin"] else "0"]
        t.add_row(*cells)
    console.print(t)
    console.print(f"[bold]wall hits: {rep['wall_hits']} of {rep['answers']}[/]   unparsed: {rep['unparsed']}   "
                  f"rollouts: {rep['rollouts']}   wall: {rep['wall_seconds']:.1f} s")
    if verify:
        console.print(f"[bold]with the twin: {rep['rejected']} rejected, wall hits {rep['wall_hits_with_twin']} "
                      f"of {rep['answers']}[/] (a rejected answer keeps the default parameters)")
    if json_out:
        write_json(json_out, rep)
        console.print(f"wrote {json_out}")
    if csv_out:
        write_csv(csv_out, rep["driven"])
        console.print(f"wrote {csv_out}")


def _fmt(x, spec=".3f"):
    return "-" if x is None else format(x, spec)


def _print_report(report, show_prompts: bool) -> None:
    from rich.table import Table

    t = Table(title=f"Control adaptability on {report.track}: {report.model} ({report.protocol} protocol)")
    for col in ("behaviour", "metric", "paper default", "default (rxr)", "model", "improvement %", "failures",
                "wall hits"):
        t.add_column(col, justify="right" if col not in ("behaviour",) else "left")
    for b, v in report.behaviours.items():
        t.add_row(b, v["metric"], _fmt(v["paper_baseline"]), _fmt(v["baseline"]),
                  _fmt(v["error"]), _fmt(v["improvement_pct"], "+.1f"), str(v["failures"]) + (" †" if v["failures"] else ""),
                  str(v["wall_hits"]))
    console.print(t)
    if show_prompts:
        pt = Table(title="per prompt")
        for col in ("prompt", "ref", "paper default", "default (rxr)", "model", "improvement %", "contacts"):
            pt.add_column(col)
        for r in report.prompts:
            pt.add_row(r.prompt, f"{r.reference:g}", _fmt(r.paper_baseline), _fmt(r.baseline), _fmt(r.error),
                       _fmt(r.improvement_pct, "+.1f"), "-" if r.contacts is None else str(r.contacts))
        console.print(pt)
    console.print(f"[bold]overall improvement: {_fmt(report.improvement_pct, '+.1f')} %[/]   "
                  f"extraction failures: {report.extraction_failures}   rollouts: {report.rollouts}   "
                  f"wall: {report.wall_seconds:.1f} s")
    if report.verified is not None:
        _print_verified(report)


def _print_verified(report) -> None:
    from rich.table import Table

    ver = report.verified
    t = Table(title=f"With the digital twin (--verify): rejected answers keep the defaults; {report.model}'s own row beside")
    for col in ("behaviour", "model", "model + twin", "improvement %", "improvement % + twin", "rejected",
                "wall hits", "wall hits + twin"):
        t.add_column(col, justify="left" if col == "behaviour" else "right")
    for b, v in report.behaviours.items():
        w = ver["behaviours"].get(b, {})
        t.add_row(b, _fmt(v["error"]), _fmt(w.get("error")), _fmt(v["improvement_pct"], "+.1f"),
                  _fmt(w.get("improvement_pct"), "+.1f"), str(w.get("rejected", 0)), str(v["wall_hits"]),
                  str(w.get("wall_hits", 0)))
    console.print(t)
    for p in ver["prompts"]:
        if not p["ok"]:
            console.print(f"  rejected: {p['prompt'][:60]!r}: {p['reason']}")
    why = ", ".join(f"{k} {n}" for k, n in ver["reasons"].items()) or "none"
    console.print(f"[bold]overall improvement with the twin: {_fmt(ver['improvement_pct'], '+.1f')} %[/]   "
                  f"rejected: {ver['rejected']} ({why})   checks: {ver['checks']}, "
                  f"median {_fmt(ver['check_s_median'], '.2f')} s, max {_fmt(ver['check_s_max'], '.2f')} s each")
    rt = ver.get("retry")
    if rt:
        for p in rt["prompts"]:
            got = "accepted" if p["ok"] else f"still rejected: {p['reason']}"
            console.print(f"  asked again ({p['asked_again']}x): {p['prompt'][:60]!r}: {p['params']} {got}")
        console.print(f"[bold]overall improvement with the twin and up to {rt['retries']} retries: "
                      f"{_fmt(rt['improvement_pct'], '+.1f')} %[/]   asked again: {rt['asked_again']}   "
                      f"accepted after a retry: {rt['accepted_after_retry']}   still rejected: {rt['rejected']}")


def eval_decision(
    model: str = typer.Option(..., "--model", help=lo.MODEL_HELP),
    dataset: Path = typer.Option(TEST_WINDOWS, "--dataset", help="Windows JSONL (from generate-decision-dataset; default: the shipped datasets/decision/test.jsonl).", show_default=False),
    limit: int = typer.Option(None, "--limit", help="Use N windows spread evenly over the file (all styles stay in)."),
    json_out: Path = typer.Option(None, "--json", help="Write the accuracy report as JSON."),
    completions: Path = typer.Option(None, "--completions", help="JSONL of every completion (default: runs/eval_decision/MODEL.completions.jsonl)."),
    adapter: str = lo.ADAPTER, rag_k: int = lo.RAG_K, rag_dir: str = lo.RAG_DIR,
    max_new_tokens: int = typer.Option(256, "--max-new-tokens", help="Token budget of one completion."),
    temperature: float = lo.TEMPERATURE, no_grammar: bool = lo.NO_GRAMMAR, device: str = lo.DEVICE,
    dtype: str = lo.DTYPE, timeout: float = lo.TIMEOUT,
    workers: int = typer.Option(1, "--workers", help="Judge in N processes side by side, each with its own copy of "
                                "the model and its share of the cores; greedy answers (--temperature 0) are the "
                                "same as with 1. It pays on many cores: a small model scales poorly over threads "
                                "(6 % faster with 2 on 2 cores)."),
):
    """Decision accuracy (the paper's decision table): every window x eight instructions, judged True/False."""
    from rich.table import Table

    from robotxr1_cli.datagen.labels import cases, read_windows
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.eval.decision import ParallelJudge, run_eval_decision
    from robotxr1_cli.eval.reasoning import audit_pairs
    from robotxr1_cli.files import write_json
    from robotxr1_cli.llm.backends import load_backend
    from robotxr1_cli.llm.roles import DecisionJudge, write_records
    from robotxr1_cli.modelspec import require_llm

    require_llm(model, "eval-decision")
    windows = read_windows(dataset, limit)
    opts = lo.make_options(adapter, rag_k, rag_dir, max_new_tokens, temperature, no_grammar, device, dtype, timeout)
    if workers < 1:
        raise BadConfig(f"--workers must be 1 or more, got {workers}")
    judge: DecisionJudge | ParallelJudge
    if workers > 1:
        judge = ParallelJudge(model, opts, workers)  # each worker loads the model on its first cases
    else:
        with console.status(f"loading {model}"):
            judge = DecisionJudge(load_backend(model, opts), opts)
    try:
        with progress_bar("judging", total=len(windows) * 8) as bar:
            rep = run_eval_decision(judge, windows, progress=bar.advance_to)
    finally:
        if isinstance(judge, ParallelJudge):
            judge.close()
    t = Table(title=f"Decision accuracy: {rep['model']} on {dataset.name} ({rep['cases']} cases)")
    for c in ("instruction", "accuracy %", "true/false", "failures"):
        t.add_column(c, justify="left" if c == "instruction" else "right")
    for k, v in rep["per_instruction"].items():
        t.add_row(v["instruction"], f"{v['accuracy_pct']:.1f}", f"{v['true']}/{v['false']}", str(v["failures"]))
    console.print(t)
    console.print(f"[bold]overall accuracy: {rep['accuracy_pct']:.2f} %[/]   (always answering False: "
                  f"{rep['always_false_baseline_pct']:.2f} %)   extraction failures: {rep['extraction_failures']}"
                  f"   wall: {rep['wall_seconds']:.1f} s")
    if len(judge.records) == rep["cases"]:  # the records come in the order the cases were judged
        try:
            rep["reasoning"] = audit_pairs([(k, w, r) for (k, _, w, _), r in zip(cases(windows), judge.records)])
            _audit_line(rep["reasoning"]["overall"])
        except (KeyError, TypeError, ValueError) as e:  # a window the rules cannot read: the accuracy still stands
            console.print(f"[yellow]reasoning audit skipped: a window the label rules cannot read ({e!r})[/]")
    if json_out:
        write_json(json_out, rep)
        console.print(f"wrote {json_out}")
    path = completions or Path("runs/eval_decision") / f"{lo.model_slug(model)}.completions.jsonl"
    write_records(path, judge.records)
    console.print(f"wrote {path} ({len(judge.records)} completions)")


def _audit_line(o: dict) -> None:
    """One line of the reasoning audit (robotxr1_cli.eval.reasoning) under an accuracy table."""
    if not o["parsed"]:
        console.print("reasoning audit: no completion states the rules' numbers (the 'rules' reasoning), "
                      "so there is nothing to audit")
        return
    console.print(f"reasoning audit ({o['parsed_pct']:.1f} % of completions state the rule's numbers): numbers "
                  f"right {o['numbers_right_pct']:.1f} %, the rule on them right {o['implied_right_pct']:.1f} %, "
                  f"the answer follows them {o['follows_pct']:.1f} %   (details: rxr audit-judge)")


def audit_judge(
    completions: Path = typer.Argument(..., help="Completions JSONL written by `rxr eval-decision --completions`."),
    dataset: Path = typer.Option(TEST_WINDOWS, "--dataset", help="The windows JSONL the completions were judged on "
                                 "(default: the shipped datasets/decision/test.jsonl).", show_default=False),
    json_out: Path = typer.Option(None, "--json", help="Write the audit as JSON."),
):
    """Does the judge's answer follow from its own reasoning? Reads the numbers each completion states (the 'rules'
    reasoning: a mean, a largest value, a sign count, whether the car moves), checks them against the window, applies
    the instruction's rule to them and compares that verdict with the answer, per instruction."""
    from rich.table import Table

    from robotxr1_cli.datagen.labels import read_windows
    from robotxr1_cli.errors import BadData
    from robotxr1_cli.eval.reasoning import audit
    from robotxr1_cli.files import read_jsonl, write_json

    records = read_jsonl(completions)
    if not records:
        raise BadData(f"{completions} holds no completions; pass a file from `rxr eval-decision --completions`")
    rep = audit(read_windows(dataset), records)
    t = Table(title=f"Reasoning audit: {completions.name} on {dataset.name} ({rep['overall']['cases']} cases)")
    cols = ("instruction", "cases", "parsed %", "numbers ok %", "implied ok %", "follows %", "right %")
    for c in cols:
        t.add_column(c, justify="left" if c == "instruction" else "right")
    fmt = lambda x: "-" if x is None else f"{x:.1f}"  # noqa: E731
    for c in (*rep["per_instruction"].values(), {**rep["overall"], "instruction": "all"}):
        t.add_row(c["instruction"], str(c["cases"]), fmt(c["parsed_pct"]), fmt(c["numbers_right_pct"]),
                  fmt(c["implied_right_pct"]), fmt(c["follows_pct"]), fmt(c["answer_right_pct"]))
    console.print(t)
    console.print("parsed: the reasoning states the rule's numbers; numbers ok: all within "
                  f"{rep['tolerance']} of the window's; implied ok: the rule on the stated numbers gives the label; "
                  "follows: the answer is that verdict; right: the answer is the label (of all cases)")
    _audit_line(rep["overall"])
    if json_out:
        write_json(json_out, rep)
        console.print(f"wrote {json_out}")
