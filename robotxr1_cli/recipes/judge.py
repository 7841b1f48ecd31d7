"""``rxr tiny-judge``: the tiny pipeline's decision judge alone, at a budget the hour cannot give it.

The hour trains the judge's own SFT stage beside the drivers and stops it at
150 steps. Here that stage runs alone, from the shared SFT model of a
tiny-pipeline run (or one built here the same way: the tiny model, then the
paper's own SFT data in two steps), with a checkpoint every ``save_every``
steps. By default its rows are balanced per instruction, and a second stage
(calibration) goes on from it on the rows as they come, so the judge that
learnt to read the state relearns how rare each label is. Every checkpoint
of both stages is judged on validation windows driven on a held-out
generated track; the best one (a tie goes to the earlier step) starts
grpo-decision for each seed; the best seed on the same windows is the judge,
and only then do the test windows run, once, for that stage's choice and the
chosen seed. The test windows decide nothing.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

from robotxr1_cli.datagen.labels import read_windows
from robotxr1_cli.deploy.quantize import run_quantize
from robotxr1_cli.env.pool import default_workers
from robotxr1_cli.errors import RxrError
from robotxr1_cli.files import write_jsonl
from robotxr1_cli.llm.roles import LLMOptions
from robotxr1_cli.llm.tiny import build_tiny
from robotxr1_cli.paths import TEST_WINDOWS
from robotxr1_cli.recipes.common import best_seed, git_commit, run_parallel, settings, timed, write_run
from robotxr1_cli.recipes.config import JudgeConfig, PipelineConfig
from robotxr1_cli.recipes.pipeline import (
    decision_sft_fields,
    decision_stage_rows,
    decision_validation_windows,
    grpo_decision_fields,
    judge_accuracy,
    sft_data,
    sft_stages,
)
from robotxr1_cli.recipes.report import PAPER_3B, decision_table, pub_decision, resumed_fields, resumed_note
from robotxr1_cli.recipes.resume import Resume
from robotxr1_cli.train.config import SFTRunConfig, build_config, track_list
from robotxr1_cli.train.sft import run_sft


def _candidates(sft_out: Path, steps: int, every: int, before: int = 0, stage: str = "judge") -> list[tuple[int, Path]]:
    """(step, model folder) of every checkpoint an SFT stage saved, and its final model, numbered from ``before``
    (the steps of the stages it continues). Each checkpoint gets the final model's rxr_tiny.json, so what starts
    from it (grpo-decision) trains with the tiny model's settings too."""
    found = []
    for step in range(every, steps, every):
        ck = sft_out / "checkpoints" / f"checkpoint-{step}"
        if not (ck / "config.json").is_file():
            raise RxrError(f"the {STAGE_NAMES[stage]} saved no checkpoint at step {step} in {ck.parent}")
        if (sft_out / "rxr_tiny.json").is_file():
            shutil.copyfile(sft_out / "rxr_tiny.json", ck / "rxr_tiny.json")
        found.append((before + step, ck))
    return found + [(before + steps, sft_out)]


def run_tiny_judge(cfg: JudgeConfig, say=print, resume: bool = False) -> Path:
    """Train, choose on validation and test the judge into ``cfg.out``; writes results.json and report.md (and the
    published pair); returns the report's path. ``resume``: keep what an interrupted run in ``cfg.out`` finished
    (``recipes/resume.py``)."""
    cfg.check(resume)
    t_start = time.perf_counter()
    commit = git_commit()
    pcfg = cfg.pipeline()
    out = Path(cfg.out)
    keep = Resume(out, "tiny-judge", settings(cfg), commit, resume)
    times: dict[str, float] = {}
    sft = cfg.sft or _shared_sft(pcfg, out, keep, times, say)
    stages = _judge_stages(cfg, pcfg, sft, out / "decision", keep, times, say)
    with timed(times, "decision validation windows"):
        val = decision_validation_windows(pcfg, out)
    judged = _Judged(cfg, LLMOptions(rag_k=pcfg.rag_k, max_new_tokens=pcfg.decision_budget()))
    label = cfg.quant.upper()
    say(f"validation: every checkpoint on {len(val)} windows")
    stage_val = []
    with timed(times, "validation of the checkpoints"):
        for stage, (step, model) in stages:
            stage_val.append({**judged(model, out / "decision" / f"judge-{step}-{cfg.quant}.gguf",
                                       f"tiny SFT {label} [{STAGE_NAMES[stage]}, step {step}]",
                                       {"model": "sft", "stage": stage, "step": step, "path": str(model)},
                                       val, "validation"), "step": step})
    best = max(stage_val, key=lambda d: (d["accuracy_pct"], -d["step"]))  # a tie goes to the earlier step
    job_times: dict[str, float] = {}
    grpo_val = _grpo_seeds(cfg, pcfg, best, out, keep, times, job_times, judged, val, say)
    chosen = best_seed(grpo_val, "accuracy_pct")
    say(f"test windows, once: step {best['step']} and seed {chosen['seed']}")
    test = read_windows(TEST_WINDOWS, cfg.eval_windows)
    with timed(times, "test windows"):
        decision = [judged(Path(best["path"]), out / "decision" / f"judge-{best['step']}-{cfg.quant}.gguf", best["name"],
                           {"model": "sft", "stage": best["stage"], "step": best["step"]}, test, "test"),
                    judged(out / f"grpo_dec_s{chosen['seed']}" / "merged",
                           out / f"grpo_dec_s{chosen['seed']}-{cfg.quant}.gguf", chosen["name"],
                           {"model": "sft+grpo", "seed": chosen["seed"], "step": best["step"]}, test, "test")]
    results = {"commit": commit, "command": cfg.command, "run": str(out), "seconds": round(time.perf_counter() - t_start, 1),
               "config": cfg.__dict__ | {"seeds": list(cfg.seeds)}, "sft": sft, "times": times, "job_times": job_times,
               "validation_windows": len(val), "validation_track": track_list(cfg.validation_track)[0],
               "stage_validation": stage_val, "grpo_validation": grpo_val,
               "choice": {"step": best["step"], "stage": best["stage"], "seed": chosen["seed"]}, "decision": decision,
               **keep.summary()}
    return write_run(out, results, render_judge(results), cfg.publish, "tiny-judge", published_judge(results))


def _shared_sft(pcfg: PipelineConfig, out: Path, keep: Resume, times: dict, say) -> str:
    """Without --sft: the tiny model, then the pipeline's SFT on the paper's own data; returns its folder."""
    say("init-tiny, then SFT on the paper's own data (the shared SFT the judge starts from)")
    if not keep.built("init-tiny", out / "tiny", "rxr_tiny.json"):
        with timed(times, "init-tiny"):
            build_tiny(out / "tiny", force=True)
    (out / "upstream").mkdir(exist_ok=True)
    with timed(times, "data upstream"):
        sft_data(pcfg, "upstream", out / "upstream")
    return sft_stages(pcfg, out / "tiny", out / "upstream", times, "upstream", keep)


def _judge_stages(cfg: JudgeConfig, pcfg: PipelineConfig, sft: str, dec: Path, keep: Resume, times: dict,
                  say) -> list[tuple[str, tuple[int, Path]]]:
    """The judge stage (and the calibration after it) with a checkpoint every few steps; returns every candidate
    as (stage, (step, folder))."""
    with timed(times, "data decision (judge stage)"):
        write_jsonl(dec / "sft_decision.jsonl", decision_stage_rows(pcfg))
    fields = {**decision_sft_fields(pcfg, sft, dec), "save_steps": cfg.save_every, "keep_checkpoints": 0}
    say(f"sft: the judge stage, {cfg.steps} steps on {cfg.windows} windows, a checkpoint every {cfg.save_every}")
    train = keep.stage("sft decision (judge stage)", fields)
    if train is not None:
        with timed(times, "sft decision (judge stage)"):
            run_sft(build_config(SFTRunConfig, **train))
    stages = [("judge", cand) for cand in _candidates(Path(fields["out"]), cfg.steps, cfg.save_every)]
    if not cfg.calibrate_steps:
        return stages
    # the balanced stage learns to read the state; this one, on the rows as they come, relearns the labels' prior
    write_jsonl(dec / "sft_decision_natural.jsonl", decision_stage_rows(replace(pcfg, decision_balance=False)))
    cal = {**fields, "model": fields["out"], "datasets": [str(dec / "sft_decision_natural.jsonl")],
           "out": str(dec / "calibrated"), "max_steps": cfg.calibrate_steps, "learning_rate": cfg.calibrate_lr,
           "save_steps": cfg.calibrate_every}
    say(f"sft: calibration, {cfg.calibrate_steps} steps on the natural rows at lr {cfg.calibrate_lr:g}, "
        f"a checkpoint every {cfg.calibrate_every}")
    train = keep.stage("sft decision (calibration)", cal)
    if train is not None:
        with timed(times, "sft decision (calibration)"):
            run_sft(build_config(SFTRunConfig, **train))
    return stages + [("calibration", cand) for cand in _candidates(Path(cal["out"]), cfg.calibrate_steps,
                                                                     cfg.calibrate_every, cfg.steps, "calibration")]


class _Judged:
    """A judge's accuracy on windows through its GGUF, made once per run (a resumed run makes each one again)."""

    def __init__(self, cfg: JudgeConfig, opts: LLMOptions):
        self.cfg, self.opts = cfg, opts
        self.made: set[Path] = set()

    def __call__(self, model: Path, gguf: Path, name: str, tags: dict, windows: list[dict], set_name: str) -> dict:
        if gguf not in self.made:
            run_quantize(str(model), gguf, self.cfg.quant, check=False, force=True)
            self.made.add(gguf)
        return {"name": name, **judge_accuracy(str(gguf), self.opts, windows), **tags, "quant": self.cfg.quant,
                "set": set_name}


def _grpo_seeds(cfg: JudgeConfig, pcfg: PipelineConfig, best: dict, out: Path, keep: Resume, times: dict,
                job_times: dict, judged: _Judged, val: list[dict], say) -> list[dict]:
    """grpo-decision per seed from the chosen checkpoint, two at a time; returns each seed's validation row."""
    say(f"grpo-decision from step {best['step']} ({best['accuracy_pct']:.2f} % on validation), seeds "
        + ", ".join(map(str, cfg.seeds)))
    jobs = [(f"grpo-decision seed {s}", "grpo-decision", grpo_decision_fields(pcfg, best["path"], out / f"grpo_dec_s{s}", s))
            for s in cfg.seeds]
    with timed(times, "grpo-decision, 2 jobs at a time"):
        parallel = 2 if default_workers() >= 2 else 1
        run_parallel(jobs, parallel, max(1, default_workers() // parallel), job_times, say, resume=keep)
    rows = []
    with timed(times, "validation of the seeds"):
        for s in cfg.seeds:
            rows.append(judged(out / f"grpo_dec_s{s}" / "merged", out / f"grpo_dec_s{s}-{cfg.quant}.gguf",
                               f"tiny SFT+GRPO {cfg.quant.upper()} seed {s} (from step {best['step']})",
                               {"model": "sft+grpo", "seed": s, "step": best["step"]}, val, "validation"))
    return rows


STAGE_NAMES = {"judge": "judge stage", "calibration": "calibration on the natural rows"}
PRIVATE = ("out", "publish", "command", "sft")  # the run's own paths; the command names --sft


def published_judge(res: dict) -> dict:
    """The numbers: commit, command, seconds, the choices and every validation and test row."""
    return {"commit": res["commit"], "command": res["command"], "seconds": res["seconds"], **resumed_fields(res),
            "config": {k: v for k, v in res["config"].items() if k not in PRIVATE}, "choice": res["choice"],
            "validation_windows": res["validation_windows"], "validation_track": res["validation_track"],
            "stage_validation": [pub_decision(r) | {"stage": r.get("stage", "judge"), "step": r["step"]}
                                 for r in res["stage_validation"]],
            "grpo_validation": [pub_decision(r) for r in res["grpo_validation"]],
            "decision": [pub_decision(r) for r in res["decision"]]}


def render_judge_from(out: str | Path) -> str:
    """The report again from a run's results.json (after a change to the layout)."""
    return render_judge(json.loads((Path(out) / "results.json").read_text()))


def render_judge(res: dict) -> str:
    """The Markdown report: what was chosen on validation and on what, then the test windows' table."""
    c, ch = res["config"], res["choice"]
    grpo = res["decision"][-1]
    L = ["# The tiny judge", "",
         f"Commit `{res['commit']}`, command `{res['command'] or 'rxr tiny-judge'}`, {res['seconds']:.0f} s on this "
         f"machine. Run folder: `{res['run']}`.", "", *resumed_note(res),
         f"The judge stage ({c['steps']} steps on {c['windows']} decision windows x 8 instructions, answers "
         f"reasoning in the '{c['reasoning']}' style"
         + (", each instruction's labels balanced" if c.get("balance") else "")
         + f", from the shared SFT `{res['sft']}`), a checkpoint every {c['save_every']} steps; "
         + (f"then {c['calibrate_steps']} steps on the natural rows at lr {c['calibrate_lr']:g}, a checkpoint "
            f"every {c['calibrate_every']} (steps numbered on from the judge stage); " if c.get("calibrate_steps") else "")
         + f"grpo-decision {c['grpo_decision_steps']} step{'s' if c['grpo_decision_steps'] != 1 else ''} per seed "
         f"from the best checkpoint; {c['quant'].upper()} "
         "GGUF judges through llama.cpp with their answer grammar.", "",
         f"## Choices, on {res['validation_windows']} validation windows driven on {res['validation_track']} "
         "(never trained on)", "",
         "| judge | validation % | extraction failures |", "|---|---|---|"]
    L += [f"| {d['name']} | {d['accuracy_pct']:.2f} | {d['extraction_failures']} |"
          for d in res["stage_validation"] + res["grpo_validation"]]
    stage = next((d.get("stage", "judge") for d in res["stage_validation"] if d["step"] == ch["step"]), "judge")
    L += ["", f"Chosen: the {STAGE_NAMES[stage]} at step {ch['step']} (a tie goes to the earlier step), then grpo-decision "
          f"seed {ch['seed']} (a tie goes to the lower seed). The test windows ran once, after both choices.", "",
          "## Decision accuracy (test windows; layout of the paper's Table 3)", ""]
    L += decision_table(res["decision"])
    verdict = "met" if grpo["accuracy_pct"] >= PAPER_3B["decision_sft+grpo"] and not c["eval_windows"] else "not met"
    L += ["", f"SFT+GRPO {grpo['accuracy_pct']:.2f} % against the paper's 3B {PAPER_3B['decision_sft+grpo']:.2f} % "
          f"on {grpo['windows']} test windows: **{verdict}**.", "",
          "## Wall time per stage", "", "| stage | seconds |", "|---|---|"]
    L += [f"| {k} | {v:.0f} |" for k, v in res["times"].items()]
    L += [f"| **total** | **{sum(res['times'].values()):.0f}** |", ""]
    return "\n".join(L) + "\n"
