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

import json
import random
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from robotxr1_cli.datagen.labels import INSTRUCTIONS, spread
from robotxr1_cli.datagen.sft import build_decision, build_mpc, phrasings
from robotxr1_cli.deploy.quantize import run_quantize
from robotxr1_cli.env.behaviours import BEHAVIOURS, METRIC_OF
from robotxr1_cli.eval.control import EvalControlConfig, public, run_eval_control
from robotxr1_cli.eval.decision import run_eval_decision
from robotxr1_cli.files import atomic_path, read_jsonl, write_json, write_jsonl
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions, MPCTuner
from robotxr1_cli.llm.tiny import build_tiny
from robotxr1_cli.paths import DATASETS_DIR
from robotxr1_cli.sources import resolve_source
from robotxr1_cli.train.config import GRPODecisionConfig, GRPOMPCConfig, SFTRunConfig, build_config, track_list
from robotxr1_cli.train.grpo import run_grpo_decision, run_grpo_mpc
from robotxr1_cli.train.plots import plot_training
from robotxr1_cli.train.sft import run_sft


@dataclass
class PipelineConfig:
    out: str = "runs/tiny-pipeline"
    seeds: tuple[int, ...] = (0, 1)
    rag_k: int = 2  # memories in the real prompt (the paper's 5 cost the CPU budget prompt length)
    per_behaviour: int = 100  # MPC SFT instructions per behaviour
    decision_windows: int = 60  # decision SFT windows (x 8 instructions)
    sft_short_steps: int = 300
    sft_steps: int = 500
    grpo_mpc_steps: int = 100
    grpo_decision_steps: int = 60
    grpo_prompts_per_step: int = 4  # grpo-mpc: prompts (x 4 answers) per step, so each step sees most behaviours
    # grpo-mpc, chosen on the greedy Circle check (the training objective), never on B': at 5e-5 the policy hardly
    # moved (KL 2e-4); at 2e-4 without a KL term the answers turned to garbage by step 27; 2e-4 with the KL term kept them
    grpo_learning_rate: float = 2e-4
    grpo_beta: float = 0.04  # grpo-mpc: KL weight towards the SFT model
    teacher: str = "memories"  # the ranges' middles; "memories:varied" draws each value inside its range
    # grpo-mpc training tracks. Circle alone ranks smooth answers backwards: its default drive is already steady
    # (E_S 0.12), so the memories' smoothing answer scores -160 % there and +48 % on the oval (E_S 1.08)
    grpo_tracks: str = "circle,oval"
    check_per_behaviour: int = 5  # training-track check: generated phrasings per behaviour (greedy; the training objective)
    eval_windows: int = 12  # decision test windows per evaluation (x 8 instructions)
    completion_tokens: int = 160  # the memories teacher's answers run to about 120 tokens


def _timed(times: dict, name: str, fn, *a, **kw):
    t = time.perf_counter()
    out = fn(*a, **kw)
    times[name] = round(time.perf_counter() - t, 1)
    return out


def _control(source, name: str, track: str = "grand_tour", prompts: str | None = None) -> dict:
    rep = run_eval_control(EvalControlConfig(track=track, prompts=prompts), source)
    return {"name": name, **public(rep)}


def check_set(path: Path, per_behaviour: int, track: str = "circle", seed: int = 1000) -> Path:
    """A behaviour set of generated phrasings on a training track (never B'), to score what GRPO optimises, greedily."""
    rng = random.Random(seed)
    prompts = [{"behaviour": b, "metric": METRIC_OF[b], "prompt": text,
                "reference": ref if b == "speed" else (-1.0 if b == "reverse" else 0.0)}
               for b in BEHAVIOURS for text, ref in phrasings(b, rng, per_behaviour)]
    write_json(path, {"name": f"{track} check", "track": track, "prompts": prompts})
    return path


def wall_hits_on(control: list[dict], tracks: tuple[str, ...]) -> list[dict]:
    """Every answer that hit a wall on B', driven again on each training track: does training see that crash?"""
    from robotxr1_cli.env.rollout import RolloutConfig, rollout_many

    hits: dict[str, dict] = {}
    for row in control:
        if not row["name"].startswith("tiny"):
            continue
        for b, v in row["behaviours"].items():
            for p in v.get("prompts", []):
                if p.get("crashed"):
                    h = hits.setdefault(repr(sorted(p["params"].items())), {"params": p["params"], "prompts": set(),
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


def run_tiny_pipeline(cfg: PipelineConfig, say=print) -> Path:
    GRPOMPCConfig(track=cfg.grpo_tracks).check()  # a bad track list fails now, not after SFT
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    times: dict[str, float] = {}
    opts = LLMOptions(rag_k=cfg.rag_k, max_new_tokens=cfg.completion_tokens)
    tiny = out / "tiny"
    say("init-tiny")
    _timed(times, "init-tiny", build_tiny, tiny, force=True)

    say(f"data: the {cfg.teacher} teacher (MPC) and the rules (decision)")
    teacher = resolve_source(cfg.teacher)
    t = time.perf_counter()
    short, _ = build_mpc(teacher, cfg.per_behaviour, seed=0, rag_k=0, reasoning=False)
    real, card = build_mpc(teacher, cfg.per_behaviour, seed=1, rag_k=cfg.rag_k)
    wins = spread(read_jsonl(DATASETS_DIR / "decision" / "train.jsonl"), cfg.decision_windows)
    dec, _ = build_decision(wins, None, rag_k=cfg.rag_k, seed=0)
    write_jsonl(out / "sft_short.jsonl", short)
    write_jsonl(out / "sft_real.jsonl", real + dec)
    times["data"] = round(time.perf_counter() - t, 1)

    say("sft: the answer format on short prompts, then the real prompt")
    s1 = build_config(SFTRunConfig, model=str(tiny), datasets=(str(out / "sft_short.jsonl"),), out=str(out / "sft_short"),
                      full=True, max_steps=cfg.sft_short_steps, learning_rate=2e-3, save_steps=10_000)
    _timed(times, "sft (short prompts)", run_sft, s1)
    s2 = build_config(SFTRunConfig, model=str(out / "sft_short"), datasets=(str(out / "sft_real.jsonl"),),
                      out=str(out / "sft"), full=True, max_steps=cfg.sft_steps, learning_rate=1e-3, save_steps=10_000)
    _timed(times, "sft (real prompts)", run_sft, s2)
    sft = str(out / "sft")

    grpo_mpc, grpo_dec = {}, {}
    for seed in cfg.seeds:
        say(f"grpo-mpc, seed {seed}")
        g = build_config(GRPOMPCConfig, model=sft, out=str(out / f"grpo_mpc_s{seed}"), seed=seed, rag_k=cfg.rag_k,
                         track=cfg.grpo_tracks,
                         max_steps=cfg.grpo_mpc_steps, eval_steps=0, save_steps=10_000, merge=True,
                         max_completion_length=cfg.completion_tokens, prompts_per_step=cfg.grpo_prompts_per_step,
                         learning_rate=cfg.grpo_learning_rate, beta=cfg.grpo_beta)
        _timed(times, f"grpo-mpc seed {seed}", run_grpo_mpc, g)
        grpo_mpc[seed] = str(out / f"grpo_mpc_s{seed}" / "merged")
        say(f"grpo-decision, seed {seed}")
        d = build_config(GRPODecisionConfig, model=sft, out=str(out / f"grpo_dec_s{seed}"), seed=seed, rag_k=cfg.rag_k,
                         max_steps=cfg.grpo_decision_steps, eval_steps=0, save_steps=10_000, merge=True,
                         max_completion_length=cfg.completion_tokens)
        _timed(times, f"grpo-decision seed {seed}", run_grpo_decision, d)
        grpo_dec[seed] = str(out / f"grpo_dec_s{seed}" / "merged")

    say("quantize Q5_K_M")
    t = time.perf_counter()
    q_sft = out / "sft-q5_k_m.gguf"
    run_quantize(sft, q_sft, "q5_k_m", check=False, force=True)
    q_grpo = {}
    for seed, path in grpo_mpc.items():
        q_grpo[seed] = out / f"grpo_mpc_s{seed}-q5_k_m.gguf"
        run_quantize(path, q_grpo[seed], "q5_k_m", check=False, force=True)
    times["quantize"] = round(time.perf_counter() - t, 1)

    say("evaluate: B' on the Grand Tour, decision test windows")
    t = time.perf_counter()
    control = [_control(resolve_source("default", track="grand_tour"), "default MPC"),
               _control(resolve_source("oracle", track="grand_tour"), "oracle (ceiling)"),
               _control(teacher, f"{teacher.name} teacher"),
               _control(MPCTuner(load_backend(str(tiny), opts), opts), "tiny untrained"),
               _control(MPCTuner(load_backend(sft, opts), opts), "tiny SFT")]
    control += [_control(MPCTuner(load_backend(p, opts), opts), f"tiny SFT+GRPO seed {s}") for s, p in grpo_mpc.items()]
    control.append(_control(MPCTuner(load_backend(str(q_sft), opts), opts), "tiny SFT Q5_K_M"))
    control += [_control(MPCTuner(load_backend(str(p), opts), opts), f"tiny SFT+GRPO Q5_K_M seed {s}")
                for s, p in q_grpo.items()]
    tracks = track_list(cfg.grpo_tracks)
    checks = []
    for tr in tracks:
        check = str(check_set(out / f"{tr}_check.json", cfg.check_per_behaviour, tr))
        checks += [_control(resolve_source("default", track=tr), "default MPC", tr, check),
                   _control(MPCTuner(load_backend(sft, opts), opts), "tiny SFT", tr, check)]
        checks += [_control(MPCTuner(load_backend(p, opts), opts), f"tiny SFT+GRPO seed {s}", tr, check)
                   for s, p in grpo_mpc.items()]
    hits = wall_hits_on(control, tracks)
    test = spread(read_jsonl(DATASETS_DIR / "decision" / "test.jsonl"), cfg.eval_windows)
    decision = [_decision(str(tiny), test, opts, "tiny untrained"), _decision(sft, test, opts, "tiny SFT")]
    decision += [_decision(p, test, opts, f"tiny SFT+GRPO seed {s}") for s, p in grpo_dec.items()]
    times["evaluate"] = round(time.perf_counter() - t, 1)

    for seed in cfg.seeds:
        plot_training(out / f"grpo_mpc_s{seed}")
        plot_training(out / f"grpo_dec_s{seed}")
    write_json(out / "results.json", {"control": control, "track_checks": checks, "wall_hits": hits, "decision": decision,
                                      "times": times, "config": cfg.__dict__ | {"seeds": list(cfg.seeds)},
                                      "teacher_card": card})
    report = out / "report.md"
    with atomic_path(report) as tmp:
        tmp.write_text(render_report(control, decision, times, cfg, out, checks, hits))
    return report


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
    cfg = PipelineConfig(**{"grpo_tracks": "circle", **c, "seeds": tuple(c["seeds"])})  # older runs: Circle only
    checks = res.get("track_checks", res.get("circle_check"))
    return render_report(res["control"], res["decision"], res["times"], cfg, out, checks, res.get("wall_hits"))


def render_report(control: list[dict], decision: list[dict], times: dict, cfg: PipelineConfig, out: Path,
                  checks: list[dict] | None = None, hits: list[dict] | None = None) -> str:
    tracks = track_list(cfg.grpo_tracks)
    L = ["# tiny-pipeline report", "",
         "The project's tiny model (3.5 M parameters, trained from scratch on this machine) through SFT on the",
         f"{cfg.teacher} teacher, GRPO with closed-loop driving rewards on {' and '.join(tracks)}, and Q5_K_M; "
         "evaluated on B' over the",
         "Grand Tour, which no stage trains on.", "",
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
