"""Data commands: decision windows from driving, and the decision-role evaluation."""

from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli import llm_opts as lo
from robotxr1_cli.cli.console import console, progress_bar, say_oracle
from robotxr1_cli.paths import TRAIN_WINDOWS


def _default_tracks() -> list[str]:
    from robotxr1_cli.env.tracks import find_track_file
    from robotxr1_cli.errors import TrackNotFound

    try:
        find_track_file("grand_tour")
        find_track_file("circle")
        return ["grand_tour", "circle"]
    except TrackNotFound:
        return ["oval"]


def generate_decision_dataset(
    out: Path = typer.Option(Path("runs/decision"), "--out", help="Folder for train.jsonl, test.jsonl and card.json."),
    track: list[str] = typer.Option(None, "--track", help="Tracks to drive (repeat; default: grand_tour and circle, or the built-in oval without them)."),
    train_per_style: int = typer.Option(100, "--train-per-style", help="Training windows per driving style."),
    test_per_style: int = typer.Option(25, "--test-per-style", help="Test windows per style (the paper: 25 x 8 styles = 200)."),
    seed: int = typer.Option(0, "--seed"),
):
    """Drive the simulator in eight styles, cut 3-12 sample windows at 10 Hz, label them for all eight instructions."""
    from rich.table import Table

    from robotxr1_cli.datagen.decision import generate_decision_dataset as gen
    from robotxr1_cli.datagen.labels import INSTRUCTIONS, own_rate
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.files import write_json, write_jsonl

    if train_per_style < 0 or test_per_style < 1:
        raise BadConfig("--train-per-style must be >= 0 and --test-per-style >= 1")
    tracks = list(track) if track else _default_tracks()
    from robotxr1_cli.env.families import ensure
    from robotxr1_cli.env.tracks import load_track

    ensure(tracks)  # a generated family's track (mixed-100) is written on first use, as eval-control does

    for t in tracks:
        load_track(t)  # fail fast
    with progress_bar("driving styles", total=1) as bar:
        data = gen(tracks, train_per_style, test_per_style, seed, progress=bar.advance_to)
    out.mkdir(parents=True, exist_ok=True)
    write_jsonl(out / "train.jsonl", data["train"])
    write_jsonl(out / "test.jsonl", data["test"])
    card = data["card"] | {"own_instruction_rate": {"train": own_rate(data["train"]), "test": own_rate(data["test"])}}
    write_json(out / "card.json", card)
    table = Table(title=f"class balance (test: {len(data['test'])} windows, {len(data['test']) * 8} cases)")
    for c in ("instruction", "train True", "train False", "test True", "test False"):
        table.add_column(c, justify="left" if c == "instruction" else "right")
    for k, text in INSTRUCTIONS.items():
        b1, b2 = card["balance"]["train"][k], card["balance"]["test"][k]
        table.add_row(text, str(b1["true"]), str(b1["false"]), str(b2["true"]), str(b2["false"]))
    console.print(table)
    r = Table(title="windows labelled True for their own style's instruction")
    r.add_column("style")
    r.add_column("train", justify="right")
    r.add_column("test", justify="right")
    for st, v in card["own_instruction_rate"]["test"].items():
        tr_v = card["own_instruction_rate"]["train"][st]
        r.add_row(st, "-" if tr_v is None else f"{100 * tr_v:.0f} %", "-" if v is None else f"{100 * v:.0f} %")
    console.print(r)
    console.print(f"wrote {out}/train.jsonl ({len(data['train'])}), {out}/test.jsonl ({len(data['test'])}), {out}/card.json")


def oracle(
    track: str = typer.Option("circle", "--track", help="Track to optimise on."),
    behaviour: list[str] = typer.Option(None, "--behaviour", help="Behaviours to solve (repeat; default: all four)."),
    budget: int = typer.Option(1600, "--max-rollouts", help="Rollouts in all (about 15 minutes on 2 cores on Circle)."),
    speeds: str = typer.Option("1,1.5,2,2.5,3,3.5,4,4.5,5", "--speeds", help="Grid of requested speeds for the speed behaviour [m/s]."),
    workers: int = typer.Option(None, "--workers", help="Rollout worker processes (default: all cores)."),
    seed: int = typer.Option(0, "--seed"),
    out: Path = typer.Option(None, "--output", help="Cache file (default: $RXR_HOME/oracle/TRACK.json, which --model oracle reads)."),
):
    """Find the best MPC parameters per behaviour (and per requested speed) by CMA-ES on the rollout metric.

    The result is the teacher of `generate-sft-dataset --teacher oracle` and the ceiling that
    `eval-control --model oracle` reports.
    """
    from rich.table import Table

    from robotxr1_cli.datagen.oracle import OracleConfig, optimise
    from robotxr1_cli.env.tracks import load_track
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.files import write_json
    from robotxr1_cli.sources import oracle_cache

    load_track(track)
    try:
        grid = tuple(float(x) for x in speeds.split(",") if x.strip())
    except ValueError:
        raise BadConfig(f"--speeds '{speeds}' must be comma-separated numbers, e.g. 1,2,3") from None
    cfg = OracleConfig(track=track, behaviours=tuple(behaviour) if behaviour else OracleConfig.behaviours,
                       budget=budget, speeds=grid, workers=workers, seed=seed)
    with progress_bar(f"oracle on {track}", total=budget) as bar:
        res = optimise(cfg, progress=bar.advance_to)
    path = out or oracle_cache(track)
    write_json(path, res)
    t = Table(title=f"oracle on {track}: best parameters ({res['wall_seconds']:.0f} s)")
    for c in ("behaviour", "metric", "default", "oracle", "improvement %", "parameters"):
        t.add_column(c, justify="left" if c in ("behaviour", "parameters") else "right", overflow="fold")
    for b, v in res["behaviours"].items():
        rows = [(f"speed {g['speed']:g}", g) for g in v["grid"]] if b == "speed" else [(b, v)]
        for name, g in rows:
            t.add_row(name, v["metric"], f"{g['baseline']:.3f}", f"{g['error']:.3f}", f"{g['improvement_pct']:+.1f}",
                      ", ".join(f"{k}={x:.3g}" for k, x in g["params"].items()))
    console.print(t)
    console.print(f"wrote {path}")


def generate_sft_dataset(
    role: str = typer.Option("mpc", "--role", help="mpc (instruction -> parameters) or decision (state window -> True/False)."),
    teacher: str = typer.Option(None, "--teacher", help="mpc: oracle[:FILE], memories[:varied] or openai:MODEL[@URL]; decision: rules or openai:MODEL[@URL]; either: upstream[:FILE] (the paper's own GPT-4o answers, shipped in datasets/upstream_sft) or fake:SCRIPT.json (default: oracle / rules)."),
    out: Path = typer.Option(..., "--output", help="Output chat JSONL file; a dataset card (.card.json, .card.md) is written beside it."),
    per_behaviour: int = typer.Option(100, "--per-behaviour", help="mpc: distinct instructions per behaviour."),
    answers_only: bool = typer.Option(False, "--answers-only", help="mpc, oracle teacher: the <answer> alone, no reasoning (the first stage for a model trained from scratch)."),
    track: str = typer.Option("grand_tour", "--track", help="mpc: whose oracle cache to use, and the track for --verify."),
    windows: Path = typer.Option(TRAIN_WINDOWS, "--windows-file", help="decision: labelled windows (generate-decision-dataset; default: the shipped datasets/decision/train.jsonl).", show_default=False),
    limit: int = typer.Option(None, "--limit", help="decision: use N windows spread over the file."),
    reasoning: str = typer.Option("rules", "--reasoning", help="decision, rules teacher: how the answers reason: "
                                  "rules (the numbers each rule computes), columns (the table values it reads first), "
                                  "rule-only (no number) or compare (each number followed by its side of the threshold, "
                                  "then whether the rule holds). See docs/data.md."),
    verify: bool = typer.Option(False, "--keep-verified", help="openai teacher: keep MPC answers whose rollout beats the default / decision answers that match the rule label."),
    rag_k: int = lo.RAG_K, rag_dir: str = lo.RAG_DIR, timeout: float = lo.TIMEOUT,
    seed: int = typer.Option(0, "--seed"),
):
    """SFT data in the paper's answer format, from the simulator-grounded oracle, the label rules, or a distilled model."""
    from robotxr1_cli.datagen.labels import REASONING, read_windows
    from robotxr1_cli.datagen.sft import DISTIL_PREFIXES, build_decision, build_mpc, resolve_teacher, write_card
    from robotxr1_cli.datagen.upstream import UpstreamSet, decision_rows, mpc_rows
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.files import write_jsonl
    from robotxr1_cli.sources import OracleParams

    if reasoning not in REASONING:
        raise BadConfig(f"--reasoning '{reasoning}': use one of {', '.join(REASONING)}")
    t, teacher = resolve_teacher(role, teacher, track, rag_k, rag_dir, timeout)
    if isinstance(t, OracleParams):
        say_oracle(t)
    if isinstance(t, UpstreamSet):
        with progress_bar(f"converting {t.path.name}", total=0) as bar:
            rows, card = (mpc_rows(t, rag_k, rag_dir, reasoning=not answers_only, progress=bar.advance_to)
                          if role == "mpc" else decision_rows(t, progress=bar.advance_to))
    elif role == "mpc":
        with progress_bar("writing answers", total=per_behaviour * 4) as bar:
            rows, card = build_mpc(t, per_behaviour, seed, rag_k, rag_dir, progress=bar.advance_to,
                                   verify_track=track if verify and teacher.startswith(DISTIL_PREFIXES) else None,
                                   reasoning=not answers_only)
    else:
        ws = read_windows(windows, limit)
        with progress_bar("writing answers", total=len(ws) * 8) as bar:
            rows, card = build_decision(ws, t, rag_k, rag_dir, seed, progress=bar.advance_to, verify=verify,
                                        reasoning=reasoning)
    card = card | {"teacher": teacher, "file": out.name}
    write_jsonl(out, rows)
    md = write_card(out, card)
    console.print(f"wrote {out} ({len(rows)} conversations) and {md}")
    if card.get("per_behaviour"):
        console.print("per behaviour: " + ", ".join(f"{k} {v}" for k, v in card["per_behaviour"].items()))
