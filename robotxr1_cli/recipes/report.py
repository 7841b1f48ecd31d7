"""The tiny pipeline's report: the paper's two tables, the training-track checks, wall hits, trends and times."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from robotxr1_cli.datagen.labels import INSTRUCTIONS
from robotxr1_cli.env.behaviours import BEHAVIOURS
from robotxr1_cli.files import read_jsonl
from robotxr1_cli.recipes.config import PipelineConfig
from robotxr1_cli.train.config import track_list


def _behaviour_cells(row: dict) -> str:
    """A row's improvement % per behaviour, as table cells."""
    b = row["behaviours"]
    return " | ".join(f"{b[k]['improvement_pct']:+.1f}" if b[k]["improvement_pct"] is not None else "-"
                      for k in ("centerline", "speed", "reverse", "smooth"))


def _wall_hits(row: dict) -> int:
    """Prompts whose rollout hit a wall (each scores the penalty 69, which dominates a behaviour's mean)."""
    return sum(bool(p.get("crashed")) for b in row["behaviours"].values() for p in b.get("prompts", []))


def _mean_sd(xs: list[float]) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "-"
    return f"{statistics.mean(xs):+.1f} ± {statistics.stdev(xs):.1f}" if len(xs) > 1 else f"{xs[0]:+.1f}"


def _reward_trend(run: Path) -> tuple[float, float] | None:
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()] if (
        run / "metrics.jsonl").is_file() else []
    rd = [r["rewards/r_drive/mean"] for r in rows if r.get("rewards/r_drive/mean") is not None]
    if len(rd) < 4:
        return None
    k = min(20, len(rd) // 2)
    return statistics.mean(rd[:k]), statistics.mean(rd[-k:])


def _behaviour_trend(run: Path) -> dict[str, tuple[float, float]]:
    """Mean R_drive per behaviour over the first and the last third of a grpo-mpc run's steps."""
    path = run / "completions.jsonl"
    rows = [r for r in read_jsonl(path) if r.get("r_drive") is not None] if path.is_file() else []
    if not rows:
        return {}
    n = max(r["step"] for r in rows)
    k = max(1, n // 3)
    out = {}
    for b in BEHAVIOURS:
        first = [r["r_drive"] for r in rows if r["behaviour"] == b and r["step"] <= k]
        last = [r["r_drive"] for r in rows if r["behaviour"] == b and r["step"] > n - k]
        if first and last:
            out[b] = (statistics.mean(first), statistics.mean(last))
    return out


def render_from(out: str | Path) -> str:
    """The report again from a run's results.json (after a change to the layout)."""
    out = Path(out)
    res = json.loads((out / "results.json").read_text())
    c = res["config"]
    # older runs: Circle only, and the training protocol
    cfg = PipelineConfig(**{"grpo_tracks": "circle", "eval_protocol": "train", **c, "seeds": tuple(c["seeds"])})
    checks = res.get("track_checks", res.get("circle_check"))
    return render_report(res["control"], res["decision"], res["times"], cfg, out, checks, res.get("wall_hits"))


def render_report(control: list[dict], decision: list[dict], times: dict, cfg: PipelineConfig, out: Path,
                  checks: list[dict] | None = None, hits: list[dict] | None = None) -> str:
    """The tiny-pipeline report in Markdown: control and decision tables, track checks, wall hits and stage times.

    The reward trends are read from the grpo-mpc run folders under ``out``.
    """
    tracks = track_list(cfg.grpo_tracks)
    L = ["# tiny-pipeline report", "",
         "The project's tiny model (3.5 M parameters, trained from scratch on this machine) through SFT on the",
         f"{cfg.teacher} teacher, GRPO with closed-loop driving rewards on {' and '.join(tracks)}, and Q5_K_M; "
         "evaluated on B' over the",
         f"Grand Tour, which no stage trains on (eval-control's {cfg.eval_protocol} protocol).", "",
         "## Control adaptability (B', Grand Tour; layout of the paper's Table 2)", "",
         "| model | E_C | E_V | E_R | E_S | failures | wall hits | improvement % |", "|---|---|---|---|---|---|---|---|"]
    for r in control:
        b = r["behaviours"]
        cells = [f"{b[k]['error']:.3f}" if b[k]["error"] is not None else "-" for k in ("centerline", "speed", "reverse", "smooth")]
        imp = "-" if r["improvement_pct"] is None else f"{r['improvement_pct']:+.1f}"
        fails = f"{r['extraction_failures']}" + (" †" if r["extraction_failures"] else "")
        L.append(f"| {r['name']} | " + " | ".join(cells) + f" | {fails} | {_wall_hits(r)} | {imp} |")
    grpo = [r["improvement_pct"] for r in control if r["name"].startswith("tiny SFT+GRPO seed")]
    grpo_q = [r["improvement_pct"] for r in control if r["name"].startswith("tiny SFT+GRPO Q5_K_M")]
    sft = next(r["improvement_pct"] for r in control if r["name"] == "tiny SFT")
    sft_q = next(r["improvement_pct"] for r in control if r["name"] == "tiny SFT Q5_K_M")
    L += ["", f"Improvement %, SFT+GRPO over {len(grpo)} seeds (mean ± sd): {_mean_sd(grpo)} against SFT "
          f"{_mean_sd([sft])}; as Q5_K_M: {_mean_sd(grpo_q)} against {_mean_sd([sft_q])}. Extraction failures are left "
          "out of the means (†).",
          "Per behaviour, improvement % per model:", "",
          "| model | centerline | speed | reverse | smooth |", "|---|---|---|---|---|"]
    for r in control:
        b = r["behaviours"]
        L.append(f"| {r['name']} | {_behaviour_cells(r)} |")
    if checks:
        L += ["", "## What GRPO optimises: the training tracks, generated phrasings, greedy answers", "",
              f"{cfg.check_per_behaviour} phrasings per behaviour drawn like the training prompts (B' excluded; some may "
              "repeat a training phrasing), answered greedily as in evaluation and driven on each training track.", "",
              "| track | model | centerline | speed | reverse | smooth | improvement % |", "|---|---|---|---|---|---|---|"]
        for r in checks:
            L.append(f"| {r.get('track', 'circle')} | {r['name']} | {_behaviour_cells(r)} | "
                     f"{'-' if r['improvement_pct'] is None else format(r['improvement_pct'], '+.1f')} |")
    if hits:
        L += ["", "## B' wall hits, driven again on the training tracks", "",
              "Each answer a tiny model gave that hit a wall on the Grand Tour, rolled out on the training tracks under "
              "the same protocol: where it drives safely there, no training reward ever saw that crash.", "",
              "| answer | B' prompts | models | " + " | ".join(f"on {t}" for t in tracks) + " |",
              "|---|---|---|" + "---|" * len(tracks)]
        for h in hits:
            params = ", ".join(f"{k} {v:g}" for k, v in h["params"].items())
            L.append(f"| {params} | {'; '.join(h['prompts'])} | {h['models']} | "
                     + " | ".join("wall hit" if h["crashes_on"].get(t) else "drives" for t in tracks) + " |")
    L += ["", "Mean driving reward (R_drive of the sampled answers), first against last 20 steps of each grpo-mpc run, "
          "and per behaviour over the first against the last third of the steps:", ""]
    for seed in cfg.seeds:
        tr = _reward_trend(out / f"grpo_mpc_s{seed}")
        per = _behaviour_trend(out / f"grpo_mpc_s{seed}")
        L.append(f"- seed {seed}: " + (f"{tr[0]:+.3f} -> {tr[1]:+.3f}" if tr else "too few steps") + (
            "; " + ", ".join(f"{b} {a:+.2f} -> {z:+.2f}" for b, (a, z) in per.items()) if per else ""))
    L += ["", "## Decision accuracy (test windows; layout of the paper's Table 3)", "",
          "| instruction | " + " | ".join(r["name"] for r in decision) + " |", "|---" * (len(decision) + 1) + "|"]
    for k, text in INSTRUCTIONS.items():
        L.append(f"| {text} | " + " | ".join(f"{r['per_instruction'][k]['accuracy_pct']:.1f}" for r in decision) + " |")
    L.append("| **overall** | " + " | ".join(f"**{r['accuracy_pct']:.2f}**" for r in decision) + " |")
    L.append("| extraction failures | " + " | ".join(str(r["extraction_failures"]) for r in decision) + " |")
    L += ["", f"Always answering False: {decision[0]['always_false_baseline_pct']:.2f} %.", "",
          "## Training curves", ""]
    for seed in cfg.seeds:
        L.append(f"- grpo-mpc seed {seed}: `grpo_mpc_s{seed}/plots/training.png`; grpo-decision: `grpo_dec_s{seed}/plots/training.png`")
    L += ["", "## Wall time per stage (2-core CPU)", "", "| stage | seconds |", "|---|---|"]
    L += [f"| {k} | {v:.0f} |" for k, v in times.items()]
    L += [f"| **total** | **{sum(times.values()):.0f}** |", ""]
    return "\n".join(L) + "\n"
