"""``rxr tiny-pipeline``: from an untrained model to a trained, quantized driver, with the paper's tables.

Stages, each timed: init-tiny -> SFT data (the memories teacher for the
MPC role: the changes the retrieved memories name, at the middles of the
ranges their words give, nothing rolled out; the rules for the decision
role) -> SFT in two steps (the answer format on short prompts first, then
the real prompt with its memories) -> grpo-mpc on Circle and the project's
oval (B and generated phrasings on each) and grpo-decision, each with
several seeds -> Q5_K_M GGUF of the SFT and SFT+GRPO models ->
eval-control on the Grand Tour (B', never trained on), a greedy check on
the training tracks of what grpo-mpc optimises, each B' wall hit driven
again on the training tracks, and eval-decision on the test windows. The
report (``report.md``) holds the control table in the layout of the
paper's Table 2, the decision table in the layout of its Table 3, the
reward trends, the training curves and the wall time of each stage.
"""

from __future__ import annotations

import random
import time
from contextlib import contextmanager
from pathlib import Path

from robotxr1_cli.datagen.labels import read_windows
from robotxr1_cli.datagen.sft import build_decision, build_mpc, phrasings
from robotxr1_cli.datagen.upstream import UpstreamSet, mpc_rows
from robotxr1_cli.deploy.quantize import run_quantize
from robotxr1_cli.env.behaviours import BEHAVIOURS, METRIC_OF, default_reference
from robotxr1_cli.eval.control import EvalControlConfig, run_eval_control
from robotxr1_cli.eval.decision import run_eval_decision
from robotxr1_cli.files import atomic_path, write_json, write_jsonl
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions, MPCTuner
from robotxr1_cli.llm.tiny import build_tiny
from robotxr1_cli.params import param_key
from robotxr1_cli.paths import TEST_WINDOWS, TRAIN_WINDOWS
from robotxr1_cli.recipes.config import PipelineConfig
from robotxr1_cli.recipes.report import render_report
from robotxr1_cli.sources import resolve_source
from robotxr1_cli.train.config import GRPODecisionConfig, GRPOMPCConfig, SFTRunConfig, build_config, track_list
from robotxr1_cli.train.grpo import run_grpo_decision, run_grpo_mpc
from robotxr1_cli.train.plots import plot_training
from robotxr1_cli.train.sft import run_sft


@contextmanager
def _stage(times: dict, name: str):
    """Time a stage of the run into ``times[name]`` (wall seconds)."""
    t = time.perf_counter()
    try:
        yield
    finally:
        times[name] = round(time.perf_counter() - t, 1)


def _control(source, name: str, protocol: str, track: str = "grand_tour", prompts: str | None = None) -> dict:
    rep = run_eval_control(EvalControlConfig(track=track, prompts=prompts, protocol=protocol), source)
    return {"name": name, **rep.to_json()}


def check_set(path: Path, per_behaviour: int, track: str = "circle", seed: int = 1000) -> Path:
    """A behaviour set of generated phrasings on a training track (never B'), to score what GRPO optimises, greedily."""
    rng = random.Random(seed)
    prompts = [{"behaviour": b, "metric": METRIC_OF[b], "prompt": text,
                "reference": default_reference(b, ref)}
               for b in BEHAVIOURS for text, ref in phrasings(b, rng, per_behaviour)]
    write_json(path, {"name": f"{track} check", "track": track, "prompts": prompts})
    return path


def wall_hits_on(control: list[dict], tracks: tuple[str, ...]) -> list[dict]:
    """Every answer that hit a wall on B', driven again on each training track: does training see that crash?"""
    from robotxr1_cli.env.pool import rollout_many
    from robotxr1_cli.env.rollout import RolloutConfig

    hits: dict[str, dict] = {}
    for row in control:
        if not row["name"].startswith("tiny"):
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
    for (h, t), r in zip(pairs, rollout_many(RolloutConfig(track=tracks[0]), [(h["params"], None, t) for h, t in pairs])):
        h.setdefault("crashes_on", {})[t] = bool(r.crashed)
    return out


def _decision(spec: str, windows: list[dict], opts: LLMOptions, name: str) -> dict:
    judge = DecisionJudge(load_backend(spec, opts), opts)
    rep = run_eval_decision(judge, windows)
    return {"name": name, **rep}


def _data(cfg: PipelineConfig, teacher, out: Path) -> dict:
    """SFT sets: the answer format on short prompts, then the real prompt for both roles; returns the MPC card.

    ``teacher`` None: the paper's own MPC data (``--teacher upstream``, GPT-4o's 150 answers in rxr's format).
    """
    if teacher is None:
        src = UpstreamSet("mpc")
        short, _ = mpc_rows(src, rag_k=0, reasoning=False)
        real, card = mpc_rows(src, rag_k=cfg.rag_k)
    else:
        short, _ = build_mpc(teacher, cfg.per_behaviour, seed=0, rag_k=0, reasoning=False)
        real, card = build_mpc(teacher, cfg.per_behaviour, seed=1, rag_k=cfg.rag_k)
    wins = read_windows(TRAIN_WINDOWS, cfg.decision_windows)
    dec, _ = build_decision(wins, None, rag_k=cfg.rag_k, seed=0)
    write_jsonl(out / "sft_short.jsonl", short)
    write_jsonl(out / "sft_real.jsonl", real + dec)
    return card


def _sft_stages(cfg: PipelineConfig, tiny: Path, out: Path, times: dict) -> str:
    """Full fine-tuning in two stages; returns the SFT model's folder."""
    stages = (("sft (short prompts)", tiny, "sft_short.jsonl", "sft_short", cfg.sft_short_steps, cfg.sft_short_learning_rate),
              ("sft (real prompts)", out / "sft_short", "sft_real.jsonl", "sft", cfg.sft_steps, cfg.sft_learning_rate))
    for name, model, data, folder, steps, lr in stages:
        run = build_config(SFTRunConfig, model=str(model), datasets=(str(out / data),), out=str(out / folder), full=True,
                           max_steps=steps, learning_rate=lr, save_steps=10_000)
        with _stage(times, name):
            run_sft(run)
    return str(out / "sft")


def _grpo_seed(cfg: PipelineConfig, sft: str, out: Path, seed: int, times: dict, say) -> tuple[str, str]:
    """grpo-mpc and grpo-decision from the SFT model with one seed; returns their merged models."""
    say(f"grpo-mpc, seed {seed}")
    g = build_config(GRPOMPCConfig, model=sft, out=str(out / f"grpo_mpc_s{seed}"), seed=seed, rag_k=cfg.rag_k,
                     track=cfg.grpo_tracks, max_steps=cfg.grpo_mpc_steps, eval_steps=0, save_steps=10_000, merge=True,
                     max_completion_length=cfg.completion_tokens, prompts_per_step=cfg.grpo_prompts_per_step,
                     learning_rate=cfg.grpo_learning_rate, beta=cfg.grpo_beta)
    with _stage(times, f"grpo-mpc seed {seed}"):
        run_grpo_mpc(g)
    say(f"grpo-decision, seed {seed}")
    d = build_config(GRPODecisionConfig, model=sft, out=str(out / f"grpo_dec_s{seed}"), seed=seed, rag_k=cfg.rag_k,
                     max_steps=cfg.grpo_decision_steps, eval_steps=0, save_steps=10_000, merge=True,
                     max_completion_length=cfg.completion_tokens)
    with _stage(times, f"grpo-decision seed {seed}"):
        run_grpo_decision(d)
    return str(out / f"grpo_mpc_s{seed}" / "merged"), str(out / f"grpo_dec_s{seed}" / "merged")


def _evaluate(cfg: PipelineConfig, teacher, out: Path, models: dict) -> dict:
    """B' on the Grand Tour for every model, the training-track checks, the wall hits, and decision accuracy."""
    opts = LLMOptions(rag_k=cfg.rag_k, max_new_tokens=cfg.completion_tokens)
    tuner = lambda path: MPCTuner(load_backend(str(path), opts), opts)  # noqa: E731
    sft, grpo_mpc, q_grpo = models["sft"], models["grpo_mpc"], models["q_grpo"]
    control = [_control(resolve_source("default", track="grand_tour"), "default MPC", cfg.eval_protocol),
               _control(resolve_source("oracle", track="grand_tour"), "oracle (ceiling)", cfg.eval_protocol),
               *([_control(teacher, f"{teacher.name} teacher", cfg.eval_protocol)] if teacher is not None else []),
               _control(tuner(models["tiny"]), "tiny untrained", cfg.eval_protocol),
               _control(tuner(sft), "tiny SFT", cfg.eval_protocol)]
    control += [_control(tuner(p), f"tiny SFT+GRPO seed {s}", cfg.eval_protocol) for s, p in grpo_mpc.items()]
    control.append(_control(tuner(models["q_sft"]), "tiny SFT Q5_K_M", cfg.eval_protocol))
    control += [_control(tuner(p), f"tiny SFT+GRPO Q5_K_M seed {s}", cfg.eval_protocol) for s, p in q_grpo.items()]
    tracks = track_list(cfg.grpo_tracks)
    checks = []
    for tr in tracks:
        check = str(check_set(out / f"{tr}_check.json", cfg.check_per_behaviour, tr))
        checks += [_control(resolve_source("default", track=tr), "default MPC", cfg.eval_protocol, tr, check),
                   _control(tuner(sft), "tiny SFT", cfg.eval_protocol, tr, check)]
        checks += [_control(tuner(p), f"tiny SFT+GRPO seed {s}", cfg.eval_protocol, tr, check) for s, p in grpo_mpc.items()]
    test = read_windows(TEST_WINDOWS, cfg.eval_windows)
    decision = [_decision(str(models["tiny"]), test, opts, "tiny untrained"), _decision(sft, test, opts, "tiny SFT")]
    decision += [_decision(p, test, opts, f"tiny SFT+GRPO seed {s}") for s, p in models["grpo_dec"].items()]
    return {"control": control, "track_checks": checks, "wall_hits": wall_hits_on(control, tracks), "decision": decision}


def run_tiny_pipeline(cfg: PipelineConfig, say=print) -> Path:
    """Run every stage into ``cfg.out``, write ``results.json`` and ``report.md``; returns the report's path."""
    GRPOMPCConfig(track=cfg.grpo_tracks).check()  # a bad track list fails now, not after SFT
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    models: dict = {"tiny": out / "tiny", "grpo_mpc": {}, "grpo_dec": {}, "q_sft": out / "sft-q5_k_m.gguf", "q_grpo": {}}
    say("init-tiny")
    with _stage(times, "init-tiny"):
        build_tiny(models["tiny"], force=True)
    say(f"data: the {cfg.teacher} teacher (MPC) and the rules (decision)")
    teacher = None if cfg.teacher == "upstream" else resolve_source(cfg.teacher)  # upstream: a data set, no B' answers
    with _stage(times, "data"):
        card = _data(cfg, teacher, out)
    say("sft: the answer format on short prompts, then the real prompt")
    models["sft"] = _sft_stages(cfg, models["tiny"], out, times)
    for seed in cfg.seeds:
        models["grpo_mpc"][seed], models["grpo_dec"][seed] = _grpo_seed(cfg, models["sft"], out, seed, times, say)
    say("quantize Q5_K_M")
    with _stage(times, "quantize"):
        run_quantize(models["sft"], models["q_sft"], "q5_k_m", check=False, force=True)
        for seed, path in models["grpo_mpc"].items():
            models["q_grpo"][seed] = out / f"grpo_mpc_s{seed}-q5_k_m.gguf"
            run_quantize(path, models["q_grpo"][seed], "q5_k_m", check=False, force=True)
    say("evaluate: B' on the Grand Tour, decision test windows")
    with _stage(times, "evaluate"):
        res = _evaluate(cfg, teacher, out, models)
    for seed in cfg.seeds:
        plot_training(out / f"grpo_mpc_s{seed}")
        plot_training(out / f"grpo_dec_s{seed}")
    write_json(out / "results.json", {**res, "times": times, "config": cfg.__dict__ | {"seeds": list(cfg.seeds)},
                                      "teacher_card": card})
    report = out / "report.md"
    with atomic_path(report) as tmp:
        tmp.write_text(render_report(res["control"], res["decision"], times, cfg, out, res["track_checks"],
                                     res["wall_hits"]))
    return report
