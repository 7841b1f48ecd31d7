"""``rxr tiny-pipeline``: from an untrained model to trained, quantized drivers by two recipes, with the paper's tables.

Stages, each timed: init-tiny -> SFT data per teacher (the paper's own
GPT-4o answers, the memories teacher or the oracle of a training track,
for the MPC role; the rules for the decision role) -> SFT in two steps
per teacher (the answer format on short prompts, then the real prompt
with its memories) -> grpo-mpc per recipe and seed on the recipe's
tracks (Circle for the paper's recipe; Circle and generated tracks for
rxr's) -> grpo-decision per seed (the two run as processes side by side)
-> f32 and Q5_K_M GGUF of every SFT and SFT+GRPO driver, evaluated through
llama.cpp -> evaluation: the validation set (a held-out generated family,
generated phrasings) for every model, B' on the Grand Tour (never trained
on, never used for a choice), B' again with the digital twin for the
Q5_K_M drivers, every B' wall hit driven again on the training tracks,
and decision accuracy: the grpo-decision seed chosen on validation windows
driven on the first validation track, then the SFT and that seed on the
test windows (Q5_K_M GGUF judges with their answer grammar by default).

``results.json`` holds every number; ``report.md`` the tables; with
``publish`` the same report and the numbers in the published schema go to
``tiny-pipeline.md`` / ``tiny-pipeline.json`` there.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

from robotxr1_cli.datagen.labels import read_windows
from robotxr1_cli.datagen.sft import balance_labels, build_decision, build_mpc, phrasings
from robotxr1_cli.datagen.upstream import UpstreamSet, mpc_rows
from robotxr1_cli.deploy.quantize import run_quantize
from robotxr1_cli.env.behaviours import BEHAVIOURS, METRIC_OF, default_reference
from robotxr1_cli.env.families import ensure
from robotxr1_cli.env.pool import default_workers
from robotxr1_cli.eval.control import EvalControlConfig, EvalMemo, run_eval_control
from robotxr1_cli.eval.decision import ParallelJudge, run_eval_decision
from robotxr1_cli.files import write_json, write_jsonl
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions
from robotxr1_cli.llm.tiny import build_tiny
from robotxr1_cli.params import param_key
from robotxr1_cli.paths import TEST_WINDOWS, TRAIN_WINDOWS
from robotxr1_cli.recipes.common import NO_CHECKPOINT, best_seed, git_commit, run_parallel, settings, timed, write_run
from robotxr1_cli.recipes.config import PipelineConfig
from robotxr1_cli.recipes.report import published_json, render_report
from robotxr1_cli.recipes.resume import Resume
from robotxr1_cli.sources import MemoriesTeacher, OracleParams, resolve_source
from robotxr1_cli.train.config import SFTRunConfig, build_config, track_list
from robotxr1_cli.train.plots import plot_training
from robotxr1_cli.train.sft import run_sft

# seeds of the sets the recipes generate for checks and validation, apart from every training seed (0, 1, 2, ...)
CHECK_SEED, VALIDATION_SEED, VALIDATION_WINDOWS_SEED = 1000, 2000, 3000
DRIVER_QUANTS = ("f32", "q5_k_m")  # every driver's GGUFs: its own answers through llama.cpp, and the deployed one


def check_set(path: Path, per_behaviour: int, track: str = "circle", seed: int = CHECK_SEED) -> Path:
    """A behaviour set of generated phrasings on a track (never B'), to score answers greedily off B'."""
    rng = random.Random(seed)
    prompts = [{"behaviour": b, "metric": METRIC_OF[b], "prompt": text,
                "reference": default_reference(b, ref)}
               for b in BEHAVIOURS for text, ref in phrasings(b, rng, per_behaviour)]
    write_json(path, {"name": f"{track} check", "track": track, "prompts": prompts})
    return path


def wall_hits_on(control: list[dict], tracks: tuple[str, ...]) -> list[dict]:
    """Every answer a tiny model gave that hit a wall on B', driven again on each training track: does training
    see that crash?"""
    from robotxr1_cli.env.pool import rollout_many
    from robotxr1_cli.env.rollout import RolloutConfig

    hits: dict[str, dict] = {}
    for row in control:
        if not row["name"].startswith("tiny") or row.get("twin"):
            continue
        for b, v in row["behaviours"].items():
            for p in v.get("prompts", []):
                if p.get("crashed"):
                    h = hits.setdefault(param_key(p["params"]), {"params": p["params"], "prompts": set(),
                                                                            "models": set()})
                    h["prompts"].add(f"{b}: {p['prompt']}")
                    h["models"].add(row["name"])
    out = [{"params": h["params"], "prompts": sorted(h["prompts"]), "models": len(h["models"])} for h in hits.values()]
    pairs = [(h, t) for t in tracks for h in out]
    if pairs:
        jobs = [(h["params"], None, t) for h, t in pairs]
        for (h, t), r in zip(pairs, rollout_many(RolloutConfig(track=tracks[0]), jobs)):
            h.setdefault("crashes_on", {})[t] = bool(r.crashed)
    return out


def teacher_key(teacher: str, oracle_track: str) -> str:
    """A folder name for a teacher's SFT data and model: upstream, memories, memories-varied, oracle-oval,
    oracle-FILESTEM."""
    if teacher == "oracle":
        return f"oracle-{oracle_track}"
    if teacher.startswith("oracle:"):
        return f"oracle-{Path(teacher[len('oracle:'):]).stem}"
    return teacher.replace(":", "-")


def sft_data(cfg: PipelineConfig, teacher: str, out: Path) -> dict:
    """SFT sets for one teacher in ``out``: the answer format on short prompts, then the real prompt for both
    roles; returns the MPC card. ``upstream``: the paper's own MPC data (GPT-4o's 150 answers in rxr's format)."""
    if teacher == "upstream":
        src = UpstreamSet("mpc")
        short, _ = mpc_rows(src, rag_k=0, reasoning=False)
        real, card = mpc_rows(src, rag_k=cfg.rag_k)
    else:
        source = resolve_source(teacher, track=cfg.oracle_track)
        assert isinstance(source, (OracleParams, MemoriesTeacher)), teacher  # PipelineConfig.check allows no other
        short, _ = build_mpc(source, cfg.per_behaviour, seed=0, rag_k=0, reasoning=False)
        real, card = build_mpc(source, cfg.per_behaviour, seed=1, rag_k=cfg.rag_k)
    wins = read_windows(TRAIN_WINDOWS, cfg.decision_windows)
    dec, _ = build_decision(wins, None, rag_k=cfg.rag_k, seed=0)
    write_jsonl(out / "sft_short.jsonl", short)
    write_jsonl(out / "sft_real.jsonl", real + dec)
    return card


def decision_stage_rows(cfg: PipelineConfig) -> list[dict]:
    """The judge stage's SFT rows: ``decision_sft_windows`` training windows spread over the shipped train set, each
    with all eight instructions and the rules' answers in ``decision_reasoning``'s style (the prompt the judge is
    evaluated with); with ``decision_balance`` each instruction's labels are balanced."""
    rows, _ = build_decision(read_windows(TRAIN_WINDOWS, cfg.decision_sft_windows), None, rag_k=cfg.rag_k, seed=0,
                             reasoning=cfg.decision_reasoning)
    return balance_labels(rows) if cfg.decision_balance else rows


def sft_stages(cfg: PipelineConfig, tiny: Path, out: Path, times: dict, label: str, resume: Resume) -> str:
    """Full fine-tuning in two stages in ``out`` (each kept with ``--resume`` when it can be); returns the SFT
    model's folder."""
    stages = ((f"sft {label} (short prompts)", tiny, "sft_short.jsonl", "sft_short", cfg.sft_short_steps,
               cfg.sft_short_learning_rate),
              (f"sft {label} (real prompts)", out / "sft_short", "sft_real.jsonl", "sft", cfg.sft_steps,
               cfg.sft_learning_rate))
    for name, model, data, folder, steps, lr in stages:
        fields = resume.stage(name, {"model": str(model), "datasets": [str(out / data)], "out": str(out / folder),
                                     "full": True, "max_steps": steps, "learning_rate": lr, "save_steps": NO_CHECKPOINT})
        if fields is not None:
            with timed(times, name):
                run_sft(build_config(SFTRunConfig, **fields))
    return str(out / "sft")


def _grpo_fields(cfg: PipelineConfig, sft: str, out: Path, seed: int) -> dict:
    return {"model": sft, "out": str(out), "seed": seed, "rag_k": cfg.rag_k, "eval_steps": 0, "save_steps": NO_CHECKPOINT,
            "merge": True, "max_completion_length": cfg.completion_tokens}


def grpo_mpc_fields(cfg: PipelineConfig, sft: str, tracks: str, out: Path, seed: int, workers: int) -> dict:
    """The grpo-mpc config of one recipe and seed (``rxr grpo-mpc --config`` reads it)."""
    return {**_grpo_fields(cfg, sft, out, seed), "workers": workers, "track": tracks, "max_steps": cfg.grpo_mpc_steps,
            "prompts_per_step": cfg.grpo_prompts_per_step, "learning_rate": cfg.grpo_learning_rate,
            "beta": cfg.grpo_beta, "smooth_metric": cfg.smooth_metric}


def decision_sft_fields(cfg: PipelineConfig, sft: str, out: Path) -> dict:
    """The judge's own SFT stage (``rxr sft --config`` reads it): the shared SFT model, decision rows only."""
    return {"model": sft, "datasets": [str(out / "sft_decision.jsonl")], "out": str(out / "sft"), "full": True,
            "max_steps": cfg.decision_sft_steps, "learning_rate": cfg.sft_learning_rate, "save_steps": NO_CHECKPOINT}


def grpo_decision_fields(cfg: PipelineConfig, sft: str, out: Path, seed: int) -> dict:
    return {**_grpo_fields(cfg, sft, out, seed), "max_steps": cfg.grpo_decision_steps,
            "max_completion_length": cfg.decision_budget()}


class _Evaluator:
    """eval-control and eval-decision for the pipeline's models, each result a row with its recipe, seed, quant."""

    def __init__(self, cfg: PipelineConfig, out: Path):
        self.cfg = cfg
        self.opts = LLMOptions(rag_k=cfg.rag_k, max_new_tokens=cfg.completion_tokens)
        self.dec_opts = LLMOptions(rag_k=cfg.rag_k, max_new_tokens=cfg.decision_budget())
        self.val_tracks = track_list(cfg.validation_tracks)
        ensure(self.val_tracks)
        self.val_sets = {t: str(check_set(out / f"validation_{t}.json", cfg.validation_per_behaviour, t, seed=VALIDATION_SEED))
                         for t in self.val_tracks}
        self.memo = EvalMemo()  # one drive per distinct answer and track over every model
        self.done: dict[tuple, dict] = {}  # a model evaluated under two names (one SFT for two recipes) runs once

    def control(self, spec: str, name: str, tags: dict, track: str = "grand_tour", prompts: str | None = None,
                verify: bool = False, table_track: str | None = None) -> list[dict]:
        """One model's rows on a track: its own, and with ``verify`` the twin-shielded one. ``spec`` is any
        ``--model`` spec; a fixed table (the oracle) answers from ``table_track`` (default: the track driven)."""
        key = (spec, table_track, track, prompts, verify)
        if key not in self.done:
            source = resolve_source(spec, self.opts, track=table_track or track)
            self.done[key] = run_eval_control(EvalControlConfig(track=track, prompts=prompts, verify=verify,
                                                                protocol=self.cfg.eval_protocol),
                                              source, memo=self.memo).to_json()
        rep = self.done[key]
        own = {k: v for k, v in rep.items() if k not in ("verified", "model")}
        rows = [{"name": name, "source": rep["model"], **own, **tags, "twin": False}]
        if verify and rep.get("verified"):
            v = rep["verified"]
            rows.append({"name": f"{name} + twin", **tags, "twin": True, "track": track,
                         "improvement_pct": v["improvement_pct"], "extraction_failures": rep["extraction_failures"],
                         "rejected": v["rejected"], "reasons": v["reasons"], "check_s_median": v["check_s_median"],
                         "behaviours": {b: {**rep["behaviours"][b], **x} for b, x in v["behaviours"].items()},
                         "verdicts": v["prompts"]})
        return rows

    def validation(self, spec: str, name: str, tags: dict, table_track: str | None = None) -> list[dict]:
        return [r for t in self.val_tracks for r in self.control(spec, name, tags, t, self.val_sets[t],
                                                                 table_track=table_track)]

    def decision(self, spec: str, name: str, tags: dict, windows: list[dict], label: str) -> dict:
        """Decision accuracy of a judge on ``windows`` (``label`` names the set: test, validation)."""
        key = ("decision", str(spec), label, len(windows))
        if key not in self.done:
            self.done[key] = judge_accuracy(str(spec), self.dec_opts, windows)
        return {"name": name, **self.done[key], **tags, "set": label}


def judge_accuracy(spec: str, opts: LLMOptions, windows: list[dict]) -> dict:
    """eval-decision's report of one judge on ``windows``, its ``model`` key renamed ``source``. A GGUF judge runs a
    process a core, a thread each: the same answers a little sooner (docs/language-model.md); a Hugging Face judge
    (the untrained model) stays in this process."""
    workers = default_workers()
    if workers > 1 and spec.endswith(".gguf"):
        with ParallelJudge(spec, opts, workers) as judge:
            rep = run_eval_decision(judge, windows)
    else:
        rep = run_eval_decision(DecisionJudge(load_backend(spec, opts), opts), windows)
    return {"source": rep["model"], **{k: v for k, v in rep.items() if k != "model"}}


def decision_validation_windows(cfg: PipelineConfig, out: Path) -> list[dict]:
    """Labelled decision windows driven on the first validation track (never trained on): where the decision seed
    is chosen, so the test windows decide nothing."""
    from robotxr1_cli.datagen.decision import generate_decision_dataset

    path = out / "decision_validation.jsonl"
    track = track_list(cfg.validation_tracks)[0]
    windows = generate_decision_dataset([track], 0, cfg.decision_validation_per_style, seed=VALIDATION_WINDOWS_SEED)["test"]
    write_jsonl(path, windows)
    return windows


def _evaluate(cfg: PipelineConfig, out: Path, models: dict, say) -> dict:
    """Validation for every model, B' for every model (and with the twin for the Q5_K_M drivers), wall hits, decision."""
    ev = _Evaluator(cfg, out)
    say("evaluate: validation (held-out generated tracks, generated phrasings)")
    validation = _validation_rows(cfg, ev, models)
    say("evaluate: B' on the Grand Tour")
    control = _control_rows(cfg, ev, models)
    train_tracks = tuple(dict.fromkeys(t for r in models["recipes"] for t in track_list(r["tracks"])))
    hits = wall_hits_on(control, train_tracks)
    say("evaluate: decision accuracy (the seed chosen on validation windows, then the test windows)")
    return {"validation": validation, "control": control, "wall_hits": hits, **_decision_rows(cfg, ev, models),
            "train_tracks": list(train_tracks)}


def _validation_rows(cfg: PipelineConfig, ev: _Evaluator, models: dict) -> list[dict]:
    rows = ev.validation("default", "default MPC", {"model": "default"})
    for key, teacher in models["teachers"].items():
        if teacher != "upstream":  # upstream is a data set: it has no answer for a new phrasing
            rows += ev.validation(teacher, f"{key} teacher", {"model": "teacher", "teacher": teacher},
                                  table_track=cfg.oracle_track)  # the oracle answers from its own track
    for r in models["recipes"]:
        tags = {"recipe": r["recipe"], "teacher": r["teacher"], "quant": "f32"}
        rows += ev.validation(r["sft_gguf"]["f32"], f"tiny SFT [{r['recipe']}]", {**tags, "model": "sft"})
        for seed, paths in r["grpo_gguf"].items():
            rows += ev.validation(paths["f32"], f"tiny SFT+GRPO [{r['recipe']}] seed {seed}",
                                  {**tags, "model": "sft+grpo", "seed": seed})
    return rows


def _control_rows(cfg: PipelineConfig, ev: _Evaluator, models: dict) -> list[dict]:
    rows = ev.control("default", "default MPC", {"model": "default"})
    rows += ev.control("oracle", "oracle (ceiling)", {"model": "oracle"})  # searched on the Grand Tour itself
    for key, teacher in models["teachers"].items():
        if teacher != "upstream":  # the oracle teacher answers B' from its own track's search
            rows += ev.control(teacher, f"{key} teacher", {"model": "teacher", "teacher": teacher},
                               table_track=cfg.oracle_track)
    rows += ev.control(str(models["tiny"]), "tiny untrained", {"model": "untrained", "quant": "hf"})
    for r in models["recipes"]:
        tags = {"recipe": r["recipe"], "teacher": r["teacher"]}
        for qt, label in (("f32", ""), ("q5_k_m", " Q5_K_M")):
            verify = cfg.verify and qt == "q5_k_m"
            rows += ev.control(r["sft_gguf"][qt], f"tiny SFT{label} [{r['recipe']}]",
                               {**tags, "model": "sft", "quant": qt}, verify=verify)
            for seed, paths in r["grpo_gguf"].items():
                rows += ev.control(paths[qt], f"tiny SFT+GRPO{label} [{r['recipe']}] seed {seed}",
                                   {**tags, "model": "sft+grpo", "seed": seed, "quant": qt}, verify=verify)
    return rows


def _decision_rows(cfg: PipelineConfig, ev: _Evaluator, models: dict) -> dict:
    """Every judge on the validation windows, the grpo-decision seed chosen there, then the test windows once."""
    qt = cfg.decision_quant
    label = "" if qt == "hf" else f" {qt.upper()}"
    dec_recipe = models["decision_recipe"]
    shared = [(r["sft"] if qt == "hf" else r["sft_gguf"][qt], f"tiny SFT{label} [{r['recipe']}]",
               {"model": "sft", "recipe": r["recipe"], "quant": qt}) for r in models["recipes"]]
    if cfg.decision_sft_steps:  # the judges' SFT is the judge stage's; the shared SFT shows what it adds (validation)
        judges = [(models["decision_sft"], f"tiny SFT{label} [{dec_recipe}, judge stage]",
                   {"model": "sft", "recipe": dec_recipe, "quant": qt, "stage": "judge"})]
        judges += [(spec, name, {**tags, "model": "sft-shared"}) for spec, name, tags in shared[:1]]
    else:
        judges = shared
    judges += [(path, f"tiny SFT+GRPO{label} [{dec_recipe}] seed {seed}",
                {"model": "sft+grpo", "recipe": dec_recipe, "seed": seed, "quant": qt})
               for seed, path in models["grpo_dec"].items()]
    val_windows = models["decision_validation"]
    dec_val = [ev.decision(spec, name, tags, val_windows, "validation") for spec, name, tags in judges]
    grpo_val = [d for d in dec_val if d["model"] == "sft+grpo"]
    chosen = best_seed(grpo_val, "accuracy_pct")
    test = read_windows(TEST_WINDOWS, cfg.eval_windows)
    decision = [ev.decision(str(models["tiny"]), "tiny untrained", {"model": "untrained", "quant": "hf"},
                            read_windows(TEST_WINDOWS, cfg.untrained_windows), "test")]
    decision += [ev.decision(spec, name, tags, test, "test") for spec, name, tags in judges
                 if tags["model"] == "sft" or tags.get("seed") == chosen["seed"]]
    choice = {"seed": chosen["seed"], "name": chosen["name"],
              "validation": {d["name"]: d["accuracy_pct"] for d in grpo_val}, "windows": len(val_windows),
              "track": track_list(cfg.validation_tracks)[0]}
    return {"decision": decision, "decision_validation": dec_val, "decision_choice": choice}


def run_tiny_pipeline(cfg: PipelineConfig, say=print, resume: bool = False) -> Path:
    """Run every stage into ``cfg.out``, write ``results.json`` and ``report.md`` (and the published pair); returns
    the report's path. ``resume``: keep what an interrupted run in ``cfg.out`` finished (``recipes/resume.py``)."""
    cfg.check()  # a bad recipe, teacher or track fails now, not after SFT
    t_start = time.perf_counter()
    commit = git_commit()  # the code that runs (read now: a commit made while it runs is not it)
    out = Path(cfg.out)
    keep = Resume(out, "tiny-pipeline", settings(cfg), commit, resume)
    times: dict[str, float] = {}
    tiny = out / "tiny"
    if not keep.built("init-tiny", tiny, "rxr_tiny.json"):
        say("init-tiny")
        with timed(times, "init-tiny"):
            build_tiny(tiny, force=True)
    recipes = {name: cfg.recipe(name) for name in cfg.recipes}
    teachers = {teacher_key(r.teacher, cfg.oracle_track): r.teacher for r in recipes.values()}
    sft, cards = _sft_per_teacher(cfg, teachers, tiny, out, times, keep, say)
    plan = _training_plan(cfg, recipes, sft, out, times)
    job_times: dict[str, float] = {}
    with timed(times, f"training, {plan['parallel']} jobs at a time"):
        run_parallel(plan["jobs"], plan["parallel"], plan["per_job"], job_times, say, plan["after"], keep)
    for _, command, fields in plan["jobs"]:
        if command != "sft":
            plot_training(fields["out"])
    say("GGUF: f32 (the model's own answers, through llama.cpp) and Q5_K_M")
    with timed(times, "quantize"):
        gguf = _quantize_drivers(cfg, sft, plan["rows"], out)
        dec_judge = _quantize_judges(cfg, plan, gguf, recipes)
    with timed(times, "decision validation windows"):
        dec_val = decision_validation_windows(cfg, out)
    models = {"tiny": tiny, "teachers": teachers, "recipes": plan["rows"], "grpo_dec": plan["grpo_dec"],
              "decision_sft": dec_judge, "decision_recipe": plan["decision_recipe"], "decision_validation": dec_val}
    with timed(times, "evaluate"):
        res = _evaluate(cfg, out, models, say)
    seconds = round(time.perf_counter() - t_start, 1)
    results = {**res, "times": times, "job_times": job_times, "seconds": seconds, "commit": commit, **keep.summary(),
               "command": cfg.command, "run": str(out),
               "config": cfg.__dict__ | {"seeds": list(cfg.seeds), "recipes": list(cfg.recipes)},
               "recipes": {n: {"teacher": r.teacher, "grpo_tracks": r.grpo_tracks, "about": r.about}
                           for n, r in recipes.items()},
               "teacher_cards": cards}
    return write_run(out, results, render_report(results, out), cfg.publish, "tiny-pipeline", published_json(results))


def _sft_per_teacher(cfg: PipelineConfig, teachers: dict, tiny: Path, out: Path, times: dict, keep: Resume,
                     say) -> tuple[dict[str, str], dict[str, dict]]:
    """Each teacher's SFT data and its two SFT stages: ({teacher key: SFT model}, {teacher key: data card})."""
    sft: dict[str, str] = {}
    cards: dict[str, dict] = {}
    for key, teacher in teachers.items():
        say(f"data and SFT: the {teacher} teacher (MPC) and the rules (decision)")
        (out / key).mkdir(exist_ok=True)
        with timed(times, f"data {key}"):
            cards[key] = sft_data(cfg, teacher, out / key)
        sft[key] = sft_stages(cfg, tiny, out / key, times, key, keep)
    return sft, cards


def _training_plan(cfg: PipelineConfig, recipes: dict, sft: dict[str, str], out: Path, times: dict) -> dict:
    """The training jobs (grpo-mpc per recipe and seed, the judge stage, grpo-decision per seed), what each waits
    for, and where each writes its model."""
    parallel = 2 if default_workers() >= 2 else 1  # two trainers side by side use 2 cores better than one
    per_job = max(1, default_workers() // parallel)
    jobs: list[tuple[str, str, dict]] = []
    rows: list[dict] = []
    for name, r in recipes.items():
        key = teacher_key(r.teacher, cfg.oracle_track)
        grpo = {}
        for seed in cfg.seeds:
            run = out / name / f"grpo_mpc_s{seed}"
            jobs.append((f"grpo-mpc {name} seed {seed}", "grpo-mpc",
                         grpo_mpc_fields(cfg, sft[key], r.grpo_tracks, run, seed, per_job)))
            grpo[seed] = str(run / "merged")
        rows.append({"recipe": name, "teacher": r.teacher, "tracks": r.grpo_tracks, "sft": sft[key], "grpo": grpo})
    decision_recipe = "rxr" if "rxr" in recipes else cfg.recipes[0]
    dec_sft = sft[teacher_key(recipes[decision_recipe].teacher, cfg.oracle_track)]
    judge_stage = "sft decision (judge stage)" if cfg.decision_sft_steps else None
    if judge_stage:  # the judge's own SFT stage runs first, beside the grpo-mpc jobs
        with timed(times, "data decision (judge stage)"):
            write_jsonl(out / "decision" / "sft_decision.jsonl", decision_stage_rows(cfg))
        stage = decision_sft_fields(cfg, dec_sft, out / "decision")
        jobs.insert(0, (judge_stage, "sft", stage))
        dec_sft = stage["out"]
    grpo_dec = {}
    after: dict[str, str] = {}  # grpo-decision starts from the judge stage's model
    for seed in cfg.seeds:
        run = out / f"grpo_dec_s{seed}"
        label = f"grpo-decision seed {seed}"
        jobs.append((label, "grpo-decision", grpo_decision_fields(cfg, dec_sft, run, seed)))
        if judge_stage:
            after[label] = judge_stage
        grpo_dec[seed] = str(run / "merged")
    return {"parallel": parallel, "per_job": per_job, "jobs": jobs, "rows": rows, "after": after,
            "grpo_dec": grpo_dec, "dec_sft": dec_sft, "judge_stage": judge_stage, "decision_recipe": decision_recipe}


def _quantize_drivers(cfg: PipelineConfig, sft: dict[str, str], rows: list[dict], out: Path) -> dict[str, dict[str, str]]:
    """f32 and Q5_K_M GGUFs of every SFT and SFT+GRPO driver (the rows get their paths); returns the SFT GGUFs."""
    gguf: dict[str, dict[str, str]] = {}
    for key, path in sft.items():
        gguf[key] = {}
        for qt in DRIVER_QUANTS:
            gguf[key][qt] = str(out / key / f"sft-{qt}.gguf")
            run_quantize(path, Path(gguf[key][qt]), qt, check=False, force=True)
    for row in rows:
        row["sft_gguf"] = gguf[teacher_key(row["teacher"], cfg.oracle_track)]
        row["grpo_gguf"] = {}
        for seed, path in row["grpo"].items():
            row["grpo_gguf"][seed] = {}
            for qt in DRIVER_QUANTS:
                q = out / row["recipe"] / f"grpo_mpc_s{seed}-{qt}.gguf"
                run_quantize(path, q, qt, check=False, force=True)
                row["grpo_gguf"][seed][qt] = str(q)
    return gguf


def _quantize_judges(cfg: PipelineConfig, plan: dict, gguf: dict, recipes: dict) -> str:
    """The judges as deploy-chat runs them (``decision_quant``; ``plan['grpo_dec']`` gets their paths); returns the
    judges' SFT: the judge stage's model, or the shared SFT without that stage."""
    dec_sft = plan["dec_sft"]
    if cfg.decision_quant == "hf":
        return dec_sft
    for seed, path in list(plan["grpo_dec"].items()):
        q = Path(path).parent.with_name(Path(path).parent.name + f"-{cfg.decision_quant}.gguf")
        run_quantize(path, q, cfg.decision_quant, check=False, force=True)
        plan["grpo_dec"][seed] = str(q)
    if plan["judge_stage"]:
        q = Path(dec_sft).with_name(Path(dec_sft).name + f"-{cfg.decision_quant}.gguf")
        run_quantize(dec_sft, q, cfg.decision_quant, check=False, force=True)
        return str(q)
    return gguf[teacher_key(recipes[plan["decision_recipe"]].teacher, cfg.oracle_track)][cfg.decision_quant]


