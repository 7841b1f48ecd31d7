"""Data commands: decision windows from driving, and the decision-role evaluation."""

from __future__ import annotations

from pathlib import Path

import typer

from robotxr1_cli.cli import llm_opts as lo
from robotxr1_cli.cli.console import console, progress_bar


def _default_tracks() -> list[str]:
    from robotxr1_cli.errors import TrackNotFound
    from robotxr1_cli.tracks import find_track_file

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

    from robotxr1_cli.decision import INSTRUCTIONS, generate_decision_dataset as gen, own_rate
    from robotxr1_cli.errors import BadConfig
    from robotxr1_cli.io import write_json, write_jsonl

    if train_per_style < 0 or test_per_style < 1:
        raise BadConfig("--train-per-style must be >= 0 and --test-per-style >= 1")
    tracks = list(track) if track else _default_tracks()
    from robotxr1_cli.tracks import load_track

    for t in tracks:
        load_track(t)  # fail fast
    with progress_bar("driving styles", total=1) as bar:
        data = gen(tracks, train_per_style, test_per_style, seed, progress=bar.advance_to)
    out.mkdir(parents=True, exist_ok=True)
    write_jsonl(out / "train.jsonl", data["train"])
    write_jsonl(out / "test.jsonl", data["test"])
    card = data["card"] | {"own_instruction_rate": {"train": own_rate(data["train"]), "test": own_rate(data["test"])}}
    write_json(out / "card.json", card)
    t = Table(title=f"class balance (test: {len(data['test'])} windows, {len(data['test']) * 8} cases)")
    for c in ("instruction", "train True", "train False", "test True", "test False"):
        t.add_column(c, justify="left" if c == "instruction" else "right")
    for k, text in INSTRUCTIONS.items():
        b1, b2 = card["balance"]["train"][k], card["balance"]["test"][k]
        t.add_row(text, str(b1["true"]), str(b1["false"]), str(b2["true"]), str(b2["false"]))
    console.print(t)
    r = Table(title="windows labelled True for their own style's instruction")
    r.add_column("style")
    r.add_column("train", justify="right")
    r.add_column("test", justify="right")
    for st, v in card["own_instruction_rate"]["test"].items():
        tr_v = card["own_instruction_rate"]["train"][st]
        r.add_row(st, "-" if tr_v is None else f"{100 * tr_v:.0f} %", "-" if v is None else f"{100 * v:.0f} %")
    console.print(r)
    console.print(f"wrote {out}/train.jsonl ({len(data['train'])}), {out}/test.jsonl ({len(data['test'])}), {out}/card.json")


def eval_decision(
    model: str = typer.Option(..., "--model", help=lo.MODEL_HELP),
    dataset: Path = typer.Option(Path("datasets/decision/test.jsonl"), "--dataset", help="Windows JSONL (from generate-decision-dataset)."),
    limit: int = typer.Option(None, "--limit", help="Use N windows spread evenly over the file (all styles stay in)."),
    json_out: Path = typer.Option(None, "--json", help="Write the accuracy report as JSON."),
    completions: Path = typer.Option(None, "--completions", help="JSONL of every completion (default: runs/eval_decision/MODEL.completions.jsonl)."),
    adapter: str = lo.ADAPTER, rag_k: int = lo.RAG_K, rag_dir: str = lo.RAG_DIR,
    max_new_tokens: int = typer.Option(256, "--max-new-tokens", help="Token budget of one completion."),
    temperature: float = lo.TEMPERATURE, no_grammar: bool = lo.NO_GRAMMAR, device: str = lo.DEVICE,
    dtype: str = lo.DTYPE, timeout: float = lo.TIMEOUT,
):
    """Decision accuracy (the paper's decision table): every window x eight instructions, judged True/False."""
    from rich.table import Table

    from robotxr1_cli.errors import BadConfig, BadData
    from robotxr1_cli.evaluate_decision import run_eval_decision
    from robotxr1_cli.io import read_jsonl, write_json
    from robotxr1_cli.llm import DecisionJudge, is_llm_spec, load_backend, write_records

    if not is_llm_spec(model):
        raise BadConfig("eval-decision needs a language model: FILE.gguf, openai:MODEL[@URL] or a Hugging Face model")
    windows = read_jsonl(dataset)
    if not windows or "labels" not in windows[0] or "samples" not in windows[0]:
        raise BadData(f"{dataset} holds no labelled windows; make them with `rxr generate-decision-dataset`")
    if limit and limit < len(windows):  # spread over the file, so every style stays represented
        windows = [windows[int(i * len(windows) / limit)] for i in range(limit)]
    opts = lo.make_options(adapter, rag_k, rag_dir, max_new_tokens, temperature, no_grammar, device, dtype, timeout)
    with console.status(f"loading {model}"):
        judge = DecisionJudge(load_backend(model, opts), opts)
    with progress_bar("judging", total=len(windows) * 8) as bar:
        rep = run_eval_decision(judge, windows, progress=bar.advance_to)
    t = Table(title=f"Decision accuracy: {rep['model']} on {dataset.name} ({rep['cases']} cases)")
    for c in ("instruction", "accuracy %", "true/false", "failures"):
        t.add_column(c, justify="left" if c == "instruction" else "right")
    for k, v in rep["per_instruction"].items():
        t.add_row(v["instruction"], f"{v['accuracy_pct']:.1f}", f"{v['true']}/{v['false']}", str(v["failures"]))
    console.print(t)
    console.print(f"[bold]overall accuracy: {rep['accuracy_pct']:.2f} %[/]   extraction failures: {rep['extraction_failures']}"
                  f"   wall: {rep['wall_seconds']:.1f} s")
    if json_out:
        write_json(json_out, rep)
        console.print(f"wrote {json_out}")
    path = completions or Path("runs/eval_decision") / f"{lo.model_slug(model)}.completions.jsonl"
    write_records(path, judge.records)
    console.print(f"wrote {path} ({len(judge.records)} completions)")
