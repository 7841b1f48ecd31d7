"""``rxr results-index``: one table of every published run under a results folder, made from the runs' own JSON.

A published run is a JSON file with ``commit`` and ``command`` (``tiny-pipeline.json``, ``tiny-judge.json``,
or any run whose JSON carries a ``headline``). Each row gives the run's report, the date it was published
(the last commit that wrote its JSON, when the folder is in a git checkout), the commit that produced it,
the command, its wall time and its headline figures.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from robotxr1_cli.errors import BadData
from robotxr1_cli.recipes.report import _fmt_ms


def _acc(x) -> str:
    return f"{x:.2f} %" if isinstance(x, (int, float)) else "-"


def headline(run: dict) -> str:
    """The figures a reader looks for first, from whichever kind of run this is."""
    if isinstance(run.get("headline"), str):
        return run["headline"]
    if isinstance(run.get("summary"), dict):  # tiny-pipeline
        parts = [f"{r}: SFT {s['sft_f32'][0]:+.1f} → SFT+GRPO {_fmt_ms(s.get('grpo_f32'))}"
                 for r, s in run["summary"].items() if isinstance(s, dict) and isinstance(s.get("sft_f32"), list)]
        dec = [d for d in run.get("decision", []) if d.get("model") == "sft+grpo"]
        judge = f"; judge {_acc(dec[-1]['accuracy'])} on {dec[-1]['windows']} test windows" if dec else ""
        return "B' %: " + "; ".join(parts) + judge
    if isinstance(run.get("choice"), dict):  # tiny-judge
        by_model = {d.get("model"): d for d in run.get("decision", [])}
        if "sft+grpo" in by_model:
            d = by_model["sft+grpo"]
            sft = f" (SFT {_acc(by_model['sft']['accuracy'])})" if "sft" in by_model else ""
            return f"judge {_acc(d['accuracy'])} on {d['windows']} test windows{sft}"
    return "-"


def published_runs(root: Path) -> list[Path]:
    """Every JSON under ``root`` that records a run (its commit and command), by path."""
    out = []
    for p in sorted(root.rglob("*.json")):
        try:
            run = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(run, dict) and isinstance(run.get("commit"), str) and isinstance(run.get("command"), str):
            out.append(p)
    return out


def published_on(path: Path) -> str:
    """The date of the last commit that wrote ``path`` (YYYY-MM-DD), '-' outside a checkout or before a commit."""
    try:
        r = subprocess.run(["git", "log", "-1", "--format=%cs", "--", path.name], cwd=path.parent,
                           capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "-"
    dates = r.stdout.split()
    return dates[0] if r.returncode == 0 and dates else "-"


def render_index(root: Path) -> tuple[str, int]:
    """(Markdown, number of runs) of the index of ``root``; BadData when it holds no published run."""
    runs = published_runs(root)
    if not runs:
        raise BadData(f"{root}: no published run (a JSON with 'commit' and 'command'); give the results folder, "
                      "e.g. docs/results")
    lines = ["# Published runs", "",
             "Every run below was measured on the project's 2-core CPU machines; each row links the run's report.",
             "Made by `rxr results-index` from the runs' JSON: do not edit by hand.", "",
             "| run | published | commit | command | wall | headline |", "|---|---|---|---|---|---|"]
    for p in runs:
        run = json.loads(p.read_text())
        rel = p.relative_to(root)
        report = next((r for r in (rel.with_suffix(".md"), rel.parent / "report.md") if (root / r).is_file()), rel)
        secs = run.get("seconds")
        wall = f"{secs / 60:.0f} min" if isinstance(secs, (int, float)) else "-"
        name = str(rel.parent) if str(rel.parent) != "." else rel.stem
        lines.append(f"| [{name}]({report.as_posix()}) | {published_on(p)} | {run['commit']} | "
                     f"`{run['command']}` | {wall} | {headline(run)} |")
    return "\n".join(lines) + "\n", len(runs)
