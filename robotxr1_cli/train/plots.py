"""``rxr plot-training DIR``: the paper's training figures from a run's metrics.jsonl (and evals.jsonl)."""

from __future__ import annotations

import json
from pathlib import Path

from robotxr1_cli.errors import BadData
from robotxr1_cli.files import atomic_path


def _rows(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.is_file() else []


def _smooth(y: list[float], k: int) -> list[float]:
    out, acc = [], []
    for v in y:
        acc.append(v)
        acc = acc[-k:]
        out.append(sum(acc) / len(acc))
    return out


def plot_training(run: str | Path, out: str | Path | None = None) -> list[Path]:
    """Reward (total and per function), completion length and evaluations over steps, as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run)
    rows = _rows(run / "metrics.jsonl")
    if not rows:
        raise BadData(f"{run}/metrics.jsonl holds no steps; pass the --out folder of rxr sft / grpo-mpc / grpo-decision")
    out = Path(out) if out else run / "plots"
    written = []
    steps = [r["step"] for r in rows]
    k = max(1, len(rows) // 20)
    panels = [("reward", "total reward"), ("completion_length", "completion length [tokens]"), ("loss", "loss")]
    reward_keys = sorted({key for r in rows for key in r if key.startswith("rewards/") and key.endswith("/mean")})
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, (key, label) in zip(axes, panels):
        ys = [(s, r[key]) for s, r in zip(steps, rows) if r.get(key) is not None]
        if key == "reward":
            for rk in reward_keys:
                pts = [(s, r[rk]) for s, r in zip(steps, rows) if r.get(rk) is not None]
                if pts:
                    ax.plot([p[0] for p in pts], _smooth([p[1] for p in pts], k), lw=1, label=rk.split("/")[1])
        if ys:
            ax.plot([p[0] for p in ys], [p[1] for p in ys], color="0.75", lw=0.8)
            ax.plot([p[0] for p in ys], _smooth([p[1] for p in ys], k), color="k", lw=1.6, label=f"{key} (mean of {k})")
        ax.set_xlabel("step")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(f"training: {run.name}")
    fig.tight_layout()
    with atomic_path(out / "training.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    written.append(out / "training.png")
    evals = _rows(run / "evals.jsonl")
    measure = next((k for k in ("improvement_pct", "accuracy_pct") if evals and k in evals[0]), None)
    if measure:
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot([e["step"] for e in evals], [e[measure] for e in evals], "o-")
        ax.set_xlabel("step")
        ax.set_ylabel(measure.replace("_pct", " %"))
        ax.set_title("evaluation during training")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        with atomic_path(out / "evals.png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        written.append(out / "evals.png")
    return written
