"""The tiny pipeline's report from its ``results.json``: validation, the paper's two tables per recipe, the twin,
wall hits, the done-when checks, trends and times; and the numbers in the published schema."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

from robotxr1_cli.datagen.labels import INSTRUCTIONS
from robotxr1_cli.env.behaviours import BEHAVIOURS
from robotxr1_cli.files import read_jsonl

PAPER_3B = {"sft": 50.4, "sft+grpo": 63.3, "decision_sft": 83.78, "decision_sft+grpo": 86.82}


def mean_sd(xs) -> tuple[float, float] | None:
    """Mean and sample standard deviation (0 for one value) of the values that are not None."""
    xs = [x for x in xs if x is not None]
    if not xs:
        return None
    return statistics.mean(xs), (statistics.stdev(xs) if len(xs) > 1 else 0.0)


def _fmt_ms(ms: tuple[float, float] | None) -> str:
    return "-" if ms is None else f"{ms[0]:+.1f} ± {ms[1]:.1f}"


def _pct(x) -> str:
    return "-" if x is None else f"{x:+.1f}"


def closed_loop_helps(grpo: float, sd: float, sft: float) -> bool:
    """The test of the paper's claim: SFT+GRPO beats SFT by more than twice the seed spread."""
    return grpo - sft > 2 * sd


def wall_hits(row: dict) -> int:
    """Prompts whose drive touched a wall (the twin's row: after the shield)."""
    if row.get("twin"):
        return sum(int(b.get("wall_hits", 0)) for b in row["behaviours"].values())
    return sum(bool(p.get("crashed")) for b in row["behaviours"].values() for p in b.get("prompts", []))


def wall_contacts(row: dict) -> int | None:
    """Wall contacts over every prompt's drive (the paper protocol halts the car and drives on); None for the
    twin's row, which counts prompts that touch (``wall_hits``)."""
    if row.get("twin"):
        return None
    return sum(int(p.get("contacts") or 0) for b in row["behaviours"].values() for p in b.get("prompts", []))


def _rows(res: dict, table: str, **match) -> list[dict]:
    return [r for r in res[table] if all(r.get(k) == v for k, v in match.items())]


def _imps(res: dict, table: str, **match) -> list[float]:
    return [r["improvement_pct"] for r in _rows(res, table, **match)]


def summary(res: dict) -> dict:
    """Per recipe: SFT and SFT+GRPO on B' (f32, Q5_K_M, twin) and on validation, mean ± sd over the seeds."""
    out = {}
    for name in res["config"]["recipes"]:
        s: dict = {}
        for quant in ("f32", "q5_k_m"):
            s[f"sft_{quant}"] = mean_sd(_imps(res, "control", recipe=name, model="sft", quant=quant, twin=False))
            s[f"grpo_{quant}"] = mean_sd(_imps(res, "control", recipe=name, model="sft+grpo", quant=quant, twin=False))
        s["grpo_twin"] = mean_sd(_imps(res, "control", recipe=name, model="sft+grpo", quant="q5_k_m", twin=True))
        s["sft_twin"] = mean_sd(_imps(res, "control", recipe=name, model="sft", quant="q5_k_m", twin=True))
        per_seed: dict[int, list] = {}
        for r in _rows(res, "validation", recipe=name, model="sft+grpo"):
            per_seed.setdefault(r["seed"], []).append(r["improvement_pct"])
        s["val_sft"] = mean_sd(_imps(res, "validation", recipe=name, model="sft"))
        s["val_grpo"] = mean_sd([statistics.mean(v) for v in per_seed.values() if None not in v])
        out[name] = s
    return out


def no_better_than_false(row: dict) -> bool:
    """A judge whose accuracy is not above answering False to every case (it has learnt the labels' prior only)."""
    base = row.get("always_false_baseline_pct")
    return base is not None and row["accuracy_pct"] <= base + 1e-9


def best_recipe(res: dict) -> tuple[str | None, str]:
    """The recipe whose SFT+GRPO drivers score best on validation (mean over seeds), and why, in words: the
    choice is made there, never on B'. With one recipe run, that one."""
    s = summary(res)
    scored = {n: x["val_grpo"][0] for n, x in s.items() if x.get("val_grpo")}
    if not scored:
        return (next(iter(s), None), "the only recipe run") if len(s) == 1 else (None, "no validation number")
    best = max(scored, key=lambda n: scored[n])
    if len(scored) == 1:
        return best, f"{best}, the only recipe with a validation number"
    others = ", ".join(f"{n} {v:+.1f}" for n, v in scored.items() if n != best)
    return best, f"{best}, chosen on validation: SFT+GRPO {scored[best]:+.1f} against {others}"


def done_when(res: dict) -> list[str]:
    """The three checks of the recipe (the paper's claim, rxr's driver, the judge), measured: each a sentence with its numbers (and "not measured" without them)."""
    s = summary(res)
    lines = []
    p = s.get("paper", {})
    if p.get("grpo_f32") and p.get("sft_f32"):
        (g, sd), (sft, _) = p["grpo_f32"], p["sft_f32"]
        ok = closed_loop_helps(g, sd, sft)
        lines.append(f"- Closed loop helps (paper recipe, B'): SFT+GRPO {g:+.1f} ± {sd:.1f} against SFT {sft:+.1f}; "
                     f"the gain {g - sft:+.1f} is {'more' if ok else 'not more'} than twice the seed spread "
                     f"({2 * sd:.1f}): **{'met' if ok else 'not met'}**.")
    else:
        lines.append("- Closed loop helps (paper recipe, B'): **not measured** (no B' number for its SFT or SFT+GRPO; "
                     "every answer an extraction failure, or the recipe not run).")
    best, why = best_recipe(res)
    x = s.get(best, {}) if best else {}
    if x.get("grpo_f32") and x.get("sft_f32"):
        (g, sd), (sft, _) = x["grpo_f32"], x["sft_f32"]
        ok = g >= 0 and g >= sft - sd
        q5 = ""
        if x.get("grpo_q5_k_m"):
            q5 = (f"; its Q5_K_M GGUF {_fmt_ms(x['grpo_q5_k_m'])}, which "
                  + ("also meets it" if x["grpo_q5_k_m"][0] >= 0 else "does not meet it"))
        lines.append(f"- The driver is good (rxr's best recipe, {why}; B'): SFT+GRPO {g:+.1f} ± {sd:.1f}{q5} (default "
                     f"MPC 0, the paper's 3B {PAPER_3B['sft+grpo']:+.1f}), SFT {sft:+.1f}: **{'met' if ok else 'not met'}** "
                     "(needs at least 0 and no more than one seed spread below its SFT).")
    else:
        lines.append("- The driver is good (rxr's best recipe, B'): **not measured** ("
                     + ("no B' number for its SFT or SFT+GRPO)." if best else "no validation number to choose a recipe by)."))
    dec = [r for r in res["decision"] if r["model"] == "sft+grpo"]
    choice = res.get("decision_choice")
    if dec:
        # the seed chosen on the validation windows (runs before it had a choice: the best on test, said so)
        best = next((r for r in dec if choice and r.get("seed") == choice["seed"]), None)
        how = "chosen on validation windows" if best else "the best on the test windows"
        best = best or max(dec, key=lambda r: r["accuracy_pct"])
        full = best["windows"] >= 200
        ok = best["accuracy_pct"] >= PAPER_3B["decision_sft+grpo"] and full
        verdict = "met" if ok else ("not met" if full else "not measured on all 200 windows")
        prior = (f", no better than always answering False ({best['always_false_baseline_pct']:.2f} %)"
                 if no_better_than_false(best) else "")
        lines.append(f"- Decision accuracy of the best SFT+GRPO ({best['name']}, {how}) on {best['windows']} test windows "
                     f"({best['cases']} cases): {best['accuracy_pct']:.2f} %{prior}, against the paper's 3B "
                     f"{PAPER_3B['decision_sft+grpo']:.2f} %: **{verdict}**"
                     + ("." if full else " (the check needs all 200: the hour and long budgets run them)."))
    else:
        lines.append("- Decision accuracy: **not measured** (no SFT+GRPO decision row).")
    return lines


def split_times(res: dict) -> tuple[dict, dict]:
    """(stage times, trainer job times): runs before ``job_times`` kept both in ``times``."""
    if "job_times" in res:
        return res["times"], res["job_times"]
    jobs = {k: v for k, v in res["times"].items() if k.startswith(("grpo-mpc ", "grpo-decision "))}
    return {k: v for k, v in res["times"].items() if k not in jobs}, jobs


def _reward_trend(run: Path) -> tuple[float, float, int] | None:
    """Mean R_drive of the first and the last k steps of a grpo-mpc run, and k (at most 10, half the steps)."""
    path = run / "metrics.jsonl"
    rows = read_jsonl(path) if path.is_file() else []
    rd = [r["rewards/r_drive/mean"] for r in rows if r.get("rewards/r_drive/mean") is not None]
    if len(rd) < 4:
        return None
    k = min(10, len(rd) // 2)
    return statistics.mean(rd[:k]), statistics.mean(rd[-k:]), k


def _behaviour_cells(row: dict) -> str:
    b = row["behaviours"]
    return " | ".join(_pct(b[k]["improvement_pct"]) if k in b else "-" for k in BEHAVIOURS)


def resumed_note(res: dict) -> list[str]:
    """A paragraph for a run that went on with an interrupted one (``--resume``): what it kept, and that its seconds
    are this run's alone; nothing for a run from the start."""
    if not res.get("resumed"):
        return []
    kept = ", ".join(res.get("kept", [])) or "nothing"
    cont = res.get("continued", [])
    return [f"Resumed (`--resume`): kept from the interrupted run in the same folder: {kept}"
            + (f"; went on from a checkpoint: {', '.join(cont)}" if cont else "")
            + ". The seconds above are this run's alone, and the times below leave out what was kept.", ""]


def resumed_fields(res: dict) -> dict:
    """What the published numbers say of a resumed run (its seconds are not the whole run's); nothing otherwise."""
    return {k: res[k] for k in ("resumed", "kept", "continued")} if res.get("resumed") else {}


def render_report(res: dict, run: str | Path | None = None) -> str:
    """The report in Markdown from a run's results (``results.json``); ``run`` is the run folder (for the training
    logs; default: the one the config names)."""
    out = Path(run or res["config"]["out"])
    L = _report_header(res) + ["## Done when", ""] + done_when(res) + _summary_section(res)
    L += _validation_section(res) + _control_section(res) + _twin_section(res) + _wall_hits_section(res)
    L += _decision_section(res) + _training_section(res, out) + _times_section(res)
    return "\n".join(L) + "\n"


def _report_header(res: dict) -> list[str]:
    c = res["config"]
    stages, _ = split_times(res)
    val_tracks = sorted({r["track"] for r in res["validation"]})
    L = ["# tiny-pipeline report", "",
         f"Commit `{res.get('commit', 'unknown')}`, command `{res.get('command') or 'rxr tiny-pipeline'}`, "
         f"{res.get('seconds', sum(stages.values())):.0f} s on this machine. Run folder: `{res.get('run', c['out'])}`.", "",
         *resumed_note(res),
         "The project's tiny model (trained from scratch here) through SFT, GRPO with closed-loop driving rewards "
         "and Q5_K_M, by two recipes, with GRPO seeds " + ", ".join(map(str, c["seeds"])) + " (each teacher's SFT is "
         "one run, shared by the recipes that use it). Every choice was made on the validation set (held-out generated tracks "
         f"{', '.join(val_tracks)}, generated phrasings); B' on the Grand Tour, which no stage trains on, was run once "
         f"per model at the end (eval-control's {c['eval_protocol']} protocol).", "",
         "| recipe | MPC SFT teacher | grpo-mpc tracks | what it is |", "|---|---|---|---|"]
    for name, r in res["recipes"].items():
        L.append(f"| {name} | {r['teacher']} | {r['grpo_tracks']} | {r['about']} |")
    L += ["", f"Training reward's smoothness: {c['smooth_metric']}; SFT {c['sft_short_steps']} + {c['sft_steps']} steps; "
          f"grpo-mpc {c['grpo_mpc_steps']} steps ({c['grpo_prompts_per_step']} prompts x 4 answers, lr "
          f"{c['grpo_learning_rate']:g}, KL {c['grpo_beta']:g}); " + _judge_stage(c)
          + f"grpo-decision {c['grpo_decision_steps']} steps.", ""]
    return L


def _summary_section(res: dict) -> list[str]:
    L = ["", "`make tiny-pipeline` runs both recipes (`rxr tiny-pipeline --out runs/tiny-pipeline --publish docs/results`); "
         "`--recipes paper` or `--recipes rxr` runs one, `--teacher` and `--grpo-tracks` change every recipe's (how "
         "the validation runs tried others), `--budget long` runs the same recipes longer and `--grpo-mpc-steps` or "
         "`--decision-sft-steps` one stage; `make trend` sets the published runs side by side by budget "
         "(docs/results/trend.md).", "",
         "## Summary (improvement % over the default MPC)", "",
         "SFT+GRPO cells: mean ± sd over the GRPO seeds (validation: each seed's mean over the validation tracks). "
         "SFT is one run per teacher: its B' cells have no spread, its validation cell's spread is over the validation "
         "tracks (0 with one).", "",
         "| recipe | validation SFT | validation SFT+GRPO | B' SFT | B' SFT+GRPO | B' SFT Q5_K_M | B' SFT+GRPO Q5_K_M | "
         "B' SFT+GRPO Q5_K_M + twin |", "|---|---|---|---|---|---|---|---|"]
    for name, x in summary(res).items():
        L.append(f"| {name} | {_fmt_ms(x['val_sft'])} | {_fmt_ms(x['val_grpo'])} | {_fmt_ms(x['sft_f32'])} | "
                 f"{_fmt_ms(x['grpo_f32'])} | {_fmt_ms(x['sft_q5_k_m'])} | {_fmt_ms(x['grpo_q5_k_m'])} | "
                 f"{_fmt_ms(x['grpo_twin'])} |")
    return L + [f"| the paper's 3B | | | {PAPER_3B['sft']:+.1f} † | {PAPER_3B['sft+grpo']:+.1f} | | | |", "",
                "† the paper's SFT row is its distilled SFT model.", ""]


def _validation_section(res: dict) -> list[str]:
    val_tracks = sorted({r["track"] for r in res["validation"]})
    L = ["## Validation (held-out generated tracks, generated phrasings): where the choices were made", "",
         "| model | " + " | ".join(f"{t} %" for t in val_tracks) + " | wall hits |",
         "|---|" + "---|" * len(val_tracks) + "---|"]
    for n in dict.fromkeys(r["name"] for r in res["validation"]):
        rows = {r["track"]: r for r in res["validation"] if r["name"] == n}
        L.append(f"| {n} | " + " | ".join(_pct(rows[t]["improvement_pct"]) if t in rows else "-" for t in val_tracks)
                 + f" | {sum(wall_hits(r) for r in rows.values())} |")
    return L


def _control_section(res: dict) -> list[str]:
    L = ["", "## Control adaptability (B', Grand Tour; layout of the paper's Table 2)", "",
         "| model | E_C | E_V | E_R | E_S | failures | wall hits (contacts) | improvement % |",
         "|---|---|---|---|---|---|---|---|"]
    own = [r for r in res["control"] if not r.get("twin")]
    for r in own:
        b = r["behaviours"]
        cells = [f"{b[k]['error']:.3f}" if b.get(k, {}).get("error") is not None else "-" for k in BEHAVIOURS]
        fails = f"{r['extraction_failures']}" + (" ‡" if r["extraction_failures"] else "")
        L.append(f"| {r['name']} | " + " | ".join(cells) + f" | {fails} | {wall_hits(r)} ({wall_contacts(r)}) | "
                 f"{_pct(r['improvement_pct'])} |")
    L += ["", "‡ extraction failures are left out of a behaviour's mean.", "", "Per behaviour, improvement %:", "",
          "| model | " + " | ".join(BEHAVIOURS) + " |", "|---|" + "---|" * len(BEHAVIOURS)]
    return L + [f"| {r['name']} | {_behaviour_cells(r)} |" for r in own]


def _twin_section(res: dict) -> list[str]:
    twins = [r for r in res["control"] if r.get("twin")]
    if not twins:
        return []
    L = ["", "## B' with the digital twin (Q5_K_M drivers; a rejected answer keeps the defaults)", "",
         "The model's own row is in the table above, unchanged; this is the shield's.", "",
         "| model | improvement % | rejected | reasons | wall hits | median check of its answers [s] |", "|---|---|---|---|---|---|"]
    for r in twins:
        own = next(x for x in res["control"] if x["name"] == r["name"][: -len(" + twin")] and not x.get("twin"))
        reasons = ", ".join(f"{k} {v}" for k, v in r["reasons"].items()) or "-"
        cs = "-" if r["check_s_median"] is None else f"{r['check_s_median']:.2f}"
        L.append(f"| {r['name']} | {_pct(own['improvement_pct'])} -> {_pct(r['improvement_pct'])} | {r['rejected']} | "
                 f"{reasons} | {wall_hits(own)} -> {wall_hits(r)} | {cs} |")
    return L


def _wall_hits_section(res: dict) -> list[str]:
    if not res.get("wall_hits"):
        return []
    tracks = res["train_tracks"]
    L = ["", "## B' wall hits, driven again on the training tracks", "",
         "Each answer a tiny model gave that touched a wall on the Grand Tour, driven on each training track under "
         "the training protocol: where it drives there, no training reward saw that crash.", "",
         "| answer | B' prompts | models | " + " | ".join(tracks) + " |", "|---|---|---|" + "---|" * len(tracks)]
    for h in res["wall_hits"]:
        params = ", ".join(f"{k} {v:g}" for k, v in h["params"].items())
        L.append(f"| {params} | {'; '.join(h['prompts'])} | {h['models']} | "
                 + " | ".join("hit" if h["crashes_on"].get(t) else "drives" for t in tracks) + " |")
    return L


def _decision_section(res: dict) -> list[str]:
    L = ["", "## Decision accuracy (test windows; layout of the paper's Table 3)", ""] + decision_table(res["decision"])
    choice, dval = res.get("decision_choice"), res.get("decision_validation") or []
    if choice and dval:
        L += ["", f"The grpo-decision seed on the test windows was chosen on {choice['windows']} validation windows "
              f"driven on {choice['track']} (never trained on): {choice['name']}. The test windows decide nothing. "
              "Validation accuracy:", "", "| judge | validation % | extraction failures |", "|---|---|---|"]
        L += [f"| {d['name']} | {d['accuracy_pct']:.2f} | {d['extraction_failures']} |" for d in dval]
    return L


def _training_section(res: dict, out: Path) -> list[str]:
    L = ["", "## Training", "", "Mean driving reward of the sampled answers, first against last k steps of each grpo-mpc "
         "run (curves in the run folder):", ""]
    for name in res["recipes"]:
        for seed in res["config"]["seeds"]:
            tr = _reward_trend(out / name / f"grpo_mpc_s{seed}")
            L.append(f"- {name}, seed {seed}: " + (f"{tr[0]:+.3f} -> {tr[1]:+.3f} (k = {tr[2]})" if tr else "too few steps")
                     + f"; `{name}/grpo_mpc_s{seed}/plots/training.png`")
    return L


def _times_section(res: dict) -> list[str]:
    stages, jobs = split_times(res)
    L = ["", "## Wall time per stage", "", "| stage | seconds |", "|---|---|"]
    L += [f"| {k} | {v:.0f} |" for k, v in stages.items()]
    L += [f"| **total** | **{sum(stages.values()):.0f}** |", ""]
    if jobs:
        L += ["Each trainer's own wall time, inside the training stage (two ran side by side):", "",
              "| trainer | seconds |", "|---|---|"]
        L += [f"| {k} | {v:.0f} |" for k, v in jobs.items()] + [""]
    return L


def decision_table(dec: list[dict]) -> list[str]:
    """Decision rows as the paper's Table 3 (a column a judge, a row an instruction), then the always-False
    baseline and the paper's 3B."""
    L = ["| instruction | " + " | ".join(r["name"] for r in dec) + " |", "|---" * (len(dec) + 1) + "|"]
    for k, text in INSTRUCTIONS.items():
        L.append(f"| {text} | " + " | ".join(f"{r['per_instruction'][k]['accuracy_pct']:.1f}" for r in dec) + " |")
    L.append("| **overall** | " + " | ".join(f"**{r['accuracy_pct']:.2f}**" for r in dec) + " |")
    L.append("| test windows (cases) | " + " | ".join(f"{r['windows']} ({r['cases']})" for r in dec) + " |")
    L.append("| extraction failures | " + " | ".join(str(r["extraction_failures"]) for r in dec) + " |")
    L.append("| above always False? | " + " | ".join("no" if no_better_than_false(r) else "yes" for r in dec) + " |")
    return L + ["", f"Always answering False: {dec[-1]['always_false_baseline_pct']:.2f} % (on {dec[-1]['windows']} "
                f"windows). The paper's 3B: SFT {PAPER_3B['decision_sft']:.2f} %, SFT+GRPO "
                f"{PAPER_3B['decision_sft+grpo']:.2f} %."]


def _judge_stage(c: dict) -> str:
    """The decision judges' own SFT stage, in words (a run from before it had none)."""
    if not c.get("decision_sft_steps"):
        return ""
    return (f"the judges' own SFT stage {c['decision_sft_steps']} steps on {c['decision_sft_windows']} decision windows "
            "(x 8 instructions) from the shared SFT, then ")


def render_from(out: str | Path) -> str:
    """The report again from a run's results.json (after a change to the layout)."""
    return render_report(json.loads((Path(out) / "results.json").read_text()), out)


def _pub_row(r: dict) -> dict:
    return {"model": r.get("model"), "name": r["name"], "recipe": r.get("recipe"), "teacher": r.get("teacher"),
            "seed": r.get("seed"), "quant": r.get("quant"), "twin": bool(r.get("twin")), "track": r.get("track"),
            "improvement": r["improvement_pct"], "wall_hits": wall_hits(r), "wall_contacts": wall_contacts(r),
            "extraction_failures": r["extraction_failures"]}


def pub_decision(r: dict) -> dict:
    return {"model": r["model"], "name": r["name"], "recipe": r.get("recipe"), "seed": r.get("seed"),
            "quant": r.get("quant"), "accuracy": r["accuracy_pct"], "windows": r["windows"], "cases": r["cases"],
            "extraction_failures": r["extraction_failures"]}


# the run's own paths and command line: the published file has the command, and a user's folders are theirs
PRIVATE_CONFIG = ("out", "publish", "command")


def published_json(res: dict) -> dict:
    """The numbers in the published schema: commit, command, seconds, B' rows, decision rows (and validation rows)."""
    return {"commit": res.get("commit"), "command": res.get("command"), "seconds": res.get("seconds"),
            **resumed_fields(res), "protocol": res["config"]["eval_protocol"], "recipes": res["recipes"],
            "config": {k: v for k, v in res["config"].items() if k not in PRIVATE_CONFIG},
            "rows": [_pub_row(r) for r in res["control"]],
            "validation": [_pub_row(r) for r in res["validation"]],
            "decision": [pub_decision(r) for r in res["decision"]],
            "decision_validation": [pub_decision(r) for r in res.get("decision_validation") or []],
            "decision_choice": res.get("decision_choice"),
            "summary": {k: {m: (None if v is None else list(v)) for m, v in x.items()} for k, x in summary(res).items()},
            "done_when": done_when(res)}
