"""The trend across published tiny-pipeline runs (``rxr trend``): one row per run and recipe, by training budget.

Each published ``tiny-pipeline.json`` holds one budget's numbers; set side by side they say whether a longer budget
moves the paper's claims: SFT+GRPO against SFT on B' (mean ± sd over the GRPO seeds), the same on the validation
tracks where the choices were made, and the decision accuracy of the judge chosen on the validation windows."""

from __future__ import annotations

import json
import os
from pathlib import Path

from robotxr1_cli.errors import BadData
from robotxr1_cli.files import atomic_path
from robotxr1_cli.recipes.report import _fmt_ms, _pct, closed_loop_helps

VERDICT = {None: "-", True: "yes", False: "no"}  # closed_loop_helps of a row, as printed

# the budget fields a trend is ordered by, the training steps of each stage (config keys of a published run)
BUDGET = ("sft_short_steps", "sft_steps", "grpo_mpc_steps", "decision_sft_steps", "grpo_decision_steps")


def load_run(path: str | Path) -> dict:
    """One published run, checked for what a trend reads (its summary and the config that made it)."""
    p = Path(path)
    try:
        run = json.loads(p.read_text())
    except FileNotFoundError:
        raise BadData(f"{p}: no such file; give tiny-pipeline.json files that `rxr tiny-pipeline --publish` wrote") from None
    except json.JSONDecodeError as e:
        raise BadData(f"{p}: not JSON ({e.msg} at line {e.lineno}); give a tiny-pipeline.json") from None
    except (OSError, UnicodeDecodeError) as e:
        raise BadData(f"{p}: cannot read it ({e}); give a tiny-pipeline.json file") from None
    if not isinstance(run, dict) or not isinstance(run.get("summary"), dict):
        raise BadData(f"{p}: no 'summary'; give a tiny-pipeline.json that `rxr tiny-pipeline --publish` wrote")
    cfg = run.get("config")
    cfg = cfg if isinstance(cfg, dict) else {}
    missing = [k for k in BUDGET if not isinstance(cfg.get(k), int)]
    if missing:
        raise BadData(f"{p}: its config lacks {', '.join(missing)} (published before runs recorded their budget); "
                      "rerun it with `rxr tiny-pipeline --publish`")
    run["file"] = str(p)
    return run


def _cell(pair) -> tuple[float | None, float | None]:
    return (None, None) if not pair else (float(pair[0]), float(pair[1]))


def _decision(run: dict, recipe: str) -> float | None:
    """Test-window accuracy of the recipe's judge chosen on the validation windows (older runs: the best on test);
    None for a recipe whose judges the run did not train (a run trains one recipe's)."""
    rows = [r for r in run.get("decision") or [] if r.get("model") == "sft+grpo" and r.get("recipe") == recipe]
    choice = (run.get("decision_choice") or {}).get("name")
    chosen = [r for r in rows if r.get("name") == choice] if choice else rows
    return max((r["accuracy"] for r in chosen), default=None)


def trend_rows(runs: list[dict]) -> list[dict]:
    """One row per run and recipe: its budget, B' and validation cells (mean, sd), the closed-loop gain against
    twice the seed spread, the chosen judge's test accuracy and the run's wall time; by recipe, then budget."""
    out = []
    for run in runs:
        cfg = run["config"]
        for recipe, s in run["summary"].items():
            sft, _ = _cell(s.get("sft_f32"))
            grpo, sd = _cell(s.get("grpo_f32"))
            vs, _ = _cell(s.get("val_sft"))
            vg, vsd = _cell(s.get("val_grpo"))
            q, qsd = _cell(s.get("grpo_q5_k_m"))
            gain = None if grpo is None or sft is None else grpo - sft
            out.append({"recipe": recipe, "commit": run.get("commit"), "file": run["file"],
                        **{k: cfg[k] for k in BUDGET}, "seeds": len(cfg.get("seeds") or []),
                        # a resumed run's seconds are its last invocation's alone: no measure of the budget
                        "seconds": None if run.get("resumed") else run.get("seconds"), "b_sft": sft, "b_grpo": grpo, "b_grpo_sd": sd,
                        "gain": gain, "twice_spread": None if sd is None else 2 * sd,
                        # one seed has no spread to beat: no verdict
                        "closed_loop_helps": None if grpo is None or sft is None or sd is None
                        or len(cfg.get("seeds") or []) < 2 else closed_loop_helps(grpo, sd, sft),
                        "b_grpo_q5_k_m": q, "b_grpo_q5_k_m_sd": qsd, "val_sft": vs, "val_grpo": vg,
                        "val_grpo_sd": vsd, "decision": _decision(run, recipe)})
    return sorted(out, key=lambda r: (r["recipe"], *(r[k] for k in BUDGET)))


def cell(m: float | None, sd: float | None = None) -> str:
    """A table cell: +m, or +m ± sd with a spread, or - without a number (the report's formats)."""
    return _pct(m) if m is None or sd is None else _fmt_ms((m, sd))


def render_trend(rows: list[dict]) -> str:
    """The trend as Markdown: a table per recipe, rows in budget order."""
    lines = ["# tiny-pipeline trend", "",
             "Published runs side by side, ordered by training budget (improvement % over the default MPC; "
             "SFT+GRPO: mean ± sd over the GRPO seeds; SFT is one run). Closed loop helps when SFT+GRPO beats SFT "
             "on B' by more than twice the seed spread. Decision: the test-window accuracy of the judge chosen on "
             "the validation windows. Seconds are each run's wall time on the machine that ran it: compare them only "
             "between runs of one machine on one day. Made by `rxr trend`.", ""]
    for recipe in dict.fromkeys(r["recipe"] for r in rows):
        lines += [f"## {recipe}", "",
                  "| SFT steps | grpo-mpc steps | judge steps | grpo-decision steps | seeds | validation SFT "
                  "| validation SFT+GRPO | B' SFT | B' SFT+GRPO | B' SFT+GRPO Q5_K_M | gain | 2 x spread "
                  "| closed loop helps | decision % | seconds | commit | run |",
                  "|" + "---|" * 17]
        for r in (x for x in rows if x["recipe"] == recipe):
            helps = VERDICT[r["closed_loop_helps"]]
            dec = "-" if r["decision"] is None else f"{r['decision']:.2f}"
            twice = "-" if r["twice_spread"] is None else f"{r['twice_spread']:.1f}"
            secs = "-" if r["seconds"] is None else f"{r['seconds']:.0f}"
            lines.append(
                f"| {r['sft_short_steps']} + {r['sft_steps']} | {r['grpo_mpc_steps']} | {r['decision_sft_steps']} "
                f"| {r['grpo_decision_steps']} | {r['seeds']} | {cell(r['val_sft'], None)} "
                f"| {cell(r['val_grpo'], r['val_grpo_sd'])} "
                f"| {cell(r['b_sft'], None)} | {cell(r['b_grpo'], r['b_grpo_sd'])} "
                f"| {cell(r['b_grpo_q5_k_m'], r['b_grpo_q5_k_m_sd'])} | {cell(r['gain'], None)} "
                f"| {twice} | {helps} | {dec} | {secs} | `{r['commit']}` | {r['file']} |")
        lines.append("")
    return "\n".join(lines)


def plot_trend(rows: list[dict], path: str | Path) -> None:
    """B' and validation SFT+GRPO (mean ± sd) against grpo-mpc steps, one colour per recipe; SFT dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = sorted({r["grpo_mpc_steps"] for r in rows})
    nudge = 0.01 * max(steps)  # recipes side by side at one step count, not on top of each other
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, (key, sd_key, sft_key, title) in zip(axes, [("b_grpo", "b_grpo_sd", "b_sft", "B' (Grand Tour)"),
                                                        ("val_grpo", "val_grpo_sd", "val_sft", "validation")]):
        for i, recipe in enumerate(dict.fromkeys(r["recipe"] for r in rows)):
            rs = sorted((r for r in rows if r["recipe"] == recipe and r[key] is not None),
                        key=lambda r: r["grpo_mpc_steps"])
            if not rs:
                continue
            x = [r["grpo_mpc_steps"] + i * nudge for r in rs]
            colour = f"C{i}"
            ax.errorbar(x, [r[key] for r in rs], yerr=[r[sd_key] or 0.0 for r in rs], marker="o", capsize=4,
                        color=colour, label=f"{recipe} SFT+GRPO")
            ax.plot(x, [r[sft_key] for r in rs], ls="--", marker="s", color=colour, alpha=0.6,
                    label=f"{recipe} SFT")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set(title=title, xlabel="grpo-mpc steps", xticks=steps)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("improvement over the default MPC [%]")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def write_trend(paths: list[str | Path], out: str | Path, plot: str | Path | None = None) -> list[dict]:
    """Read the published runs, write the Markdown trend (and its plot); return the rows."""
    if not paths:
        raise BadData("no runs given; pass tiny-pipeline.json files, e.g. docs/results/tiny-pipeline.json")
    rows = trend_rows([load_run(p) for p in paths])
    if not rows:
        raise BadData("no recipe in any run's summary; give tiny-pipeline.json files that `rxr tiny-pipeline "
                      "--publish` wrote")
    text = render_trend(rows)
    if plot:
        plot_trend(rows, plot)
        text += f"\n![trend]({os.path.relpath(Path(plot).resolve(), Path(out).resolve().parent)})\n"
    with atomic_path(out) as tmp:
        Path(tmp).write_text(text)
    return rows
