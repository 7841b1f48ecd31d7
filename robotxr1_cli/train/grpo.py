"""``rxr grpo-mpc`` and ``rxr grpo-decision``: GRPO on TRL with rewards from closed-loop driving and rule labels.

grpo-mpc: each optimizer step takes ``prompts_per_step`` training prompts
(B and generated phrasings, on Circle or on each of several tracks),
samples ``num_generations`` answers for each, rolls every parsed parameter
set out in the rollout pool that lives for the whole run, and rewards R_drive + R_fmt + R_param. Every
``eval_steps`` the model answers B' on the Grand Tour and is scored as
eval-control scores any model.

grpo-decision: windows x the eight instructions with their rule labels;
R_accuracy + R_fmt; every ``eval_steps`` the accuracy on test windows.

The rollout workers start before the model loads (forking a process whose
torch thread pools are running can hang) and die with this process.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from robotxr1_cli.datagen.labels import spread
from robotxr1_cli.env.pool import default_workers
from robotxr1_cli.env.ray_pool import make_pool
from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.eval.control import EvalControlConfig, run_eval_control
from robotxr1_cli.eval.decision import run_eval_decision
from robotxr1_cli.files import read_jsonl, write_json
from robotxr1_cli.llm.parsing import DECISION_TAGS, MPC_TAGS
from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions, MPCTuner
from robotxr1_cli.train.config import GRPODecisionConfig, GRPOMPCConfig, GRPORunConfig, vllm_mode
from robotxr1_cli.train.data import decision_rows, mpc_prompt_rows, to_dataset
from robotxr1_cli.train.rewards import AccuracyReward, DriveReward, FormatReward, ParamReward
from robotxr1_cli.train.runtime import (
    StepLog,
    append_jsonl,
    common_args,
    in_memory_backend,
    load_model,
    log_name,
    process_rank,
    quiet,
    quiet_datasets,
    save_final,
    start_run,
)


def _grpo_args(cfg: GRPORunConfig, device: str):
    from trl import GRPOConfig

    kw = dict(common_args(cfg, device), per_device_train_batch_size=cfg.prompts_per_step * cfg.num_generations,
              gradient_accumulation_steps=1, num_generations=cfg.num_generations,
              max_completion_length=cfg.max_completion_length, temperature=cfg.temperature, beta=cfg.beta,
              adam_beta1=cfg.adam_beta1, adam_beta2=cfg.adam_beta2, use_vllm=cfg.use_vllm,
              log_completions=False, shuffle_dataset=True)
    mode = vllm_mode(cfg.vllm)
    if mode is not None:
        kw["vllm_mode"] = mode[0]
        if mode[1]:
            kw["vllm_server_base_url"] = mode[1]
    return GRPOConfig(**kw)


def _timed_trainer_class():
    """GRPOTrainer that times its generate-and-score phase (the step log splits each step with it)."""
    from trl import GRPOTrainer

    class TimedGRPOTrainer(GRPOTrainer):
        rxr_timing: dict = {}

        def _generate_and_score_completions(self, inputs):
            t = time.perf_counter()
            out = super()._generate_and_score_completions(inputs)
            self.rxr_timing["generate_and_score_s"] = self.rxr_timing.get("generate_and_score_s", 0.0) + (
                time.perf_counter() - t)
            return out

    return TimedGRPOTrainer


class _Evaluator:
    """Every ``every`` steps: ``fn(backend) -> dict`` on the model in training, logged to evals.jsonl."""

    def __init__(self, out: Path, every: int, fn, timing: dict, tok, name: str):
        from transformers import TrainerCallback

        ev = self

        class _CB(TrainerCallback):
            def on_step_end(self, args, state, control, model=None, **kw):
                if every and state.global_step % every == 0 and model is not None and process_rank()[0] == 0:
                    ev.run(state.global_step, model)

        self.out, self.fn, self.timing, self.tok, self.name = out, fn, timing, tok, name
        self.callback = _CB()

    def run(self, step: int, model) -> dict:
        """Evaluate the model in training at ``step`` (in eval mode), log the result to evals.jsonl and return it."""
        was_training = model.training
        model.eval()
        t = time.perf_counter()
        try:
            res = self.fn(in_memory_backend(model, self.tok, f"{self.name}@{step}"))
        finally:
            if was_training:
                model.train()
        res = {"step": step, **res, "seconds": round(time.perf_counter() - t, 1)}
        append_jsonl(self.out / "evals.jsonl", [res])
        self.timing.update({f"eval/{k}": v for k, v in res.items() if k not in ("step", "seconds")})
        return res


def _opts(cfg: GRPORunConfig) -> LLMOptions:
    return LLMOptions(rag_k=cfg.rag_k, rag_dir=cfg.rag_dir, max_new_tokens=cfg.max_completion_length, temperature=0.0)


def _fit(cfg: GRPORunConfig, rows: list[dict], reward_funcs: list, device: str, resume, progress, eval_fn,
         timing: dict, before: list | None = None):
    """Load the model, build the (timed) GRPOTrainer with the step log and the evaluator, train."""
    out = Path(cfg.out)
    quiet_datasets()
    model, tok, peft_config = load_model(cfg, device)
    trainer_cls = _timed_trainer_class()
    trainer_cls.rxr_timing = timing
    log = StepLog(out, cfg.max_steps, timing=timing, progress=progress)
    evaluator = _Evaluator(out, cfg.eval_steps, eval_fn, timing, tok, Path(cfg.model).name)
    # order matters: the records and the step's end time are taken before an evaluation runs
    callbacks = (before or []) + [log.callback, evaluator.callback]
    trainer = trainer_cls(model=model, reward_funcs=reward_funcs, args=_grpo_args(cfg, device),
                          train_dataset=to_dataset(rows), processing_class=tok, peft_config=peft_config,
                          callbacks=callbacks)
    quiet(trainer)
    result = trainer.train(resume_from_checkpoint=resume)
    return {"steps": trainer.state.global_step, "train_loss": result.training_loss, "resumed_from": resume}, trainer, tok


def run_grpo_mpc(cfg: GRPOMPCConfig, progress=None) -> dict:
    """Train the MPC role with GRPO: format, parameter and closed-loop driving rewards on the training tracks.

    B' is evaluated on ``eval_track`` every ``eval_steps``; returns the run summary with what was saved.
    """
    from transformers import TrainerCallback

    t0 = time.perf_counter()
    device, resume, out = start_run(cfg, ("metrics.jsonl", "completions.jsonl", "evals.jsonl"))
    rows = mpc_prompt_rows(cfg.phrasings, cfg.seed, cfg.rag_k, cfg.rag_dir, cfg.tracks)
    workers = cfg.workers or default_workers()
    # the pool starts before torch loads the model, and lives for the whole run
    with make_pool(cfg.rollouts, RolloutConfig(track=cfg.tracks[0], seed=cfg.seed), workers) as pool:
        if workers > 1:  # warm the workers (each track's MPC build) before training starts
            pool.map([({}, None, t) for t in cfg.tracks for _ in range(workers)])
        drive = DriveReward(pool, floor=cfg.drive_floor, timeout=cfg.rollout_timeout, smooth=cfg.smooth_metric)

        timing: dict = {}

        class _Records(TrainerCallback):
            """completions.jsonl: every completion of the step with its parameters, rollout and rewards."""

            def on_step_end(self, args, state, control, **kw):
                recs = drive.stats.records
                if recs:
                    append_jsonl(out / log_name("completions.jsonl"), [{"step": state.global_step, **r} for r in recs])
                    timing["rollout_s"] = drive.stats.seconds
                    drive.stats.records = []

        def eval_fn(backend):
            tuner = MPCTuner(backend, _opts(cfg))
            rep = run_eval_control(EvalControlConfig(track=cfg.eval_track, workers=workers), tuner)
            return {"track": cfg.eval_track, "improvement_pct": rep.improvement_pct,
                    "extraction_failures": rep.extraction_failures,
                    **{f"{b}_pct": v["improvement_pct"] for b, v in rep.behaviours.items()}}

        summary, trainer, tok = _fit(cfg, rows, [FormatReward(MPC_TAGS), ParamReward(), drive], device, resume,
                                     progress, eval_fn, timing, before=[_Records()])
        rank, world = process_rank()
        summary |= {"prompts": len(rows), "rollout_workers": workers, "infra_failures": pool.infra_failures,
                    "wall_seconds": round(time.perf_counter() - t0, 1), "rank": rank, "world_size": world}
        write_json(out / "ranks" / f"{rank}.json", {"rank": rank, "world_size": world, "rollout_workers": workers,
                                                    "cpu_count": os.cpu_count(), "steps": summary["steps"]})
        return save_final(trainer, tok, cfg, summary) | summary


def run_grpo_decision(cfg: GRPODecisionConfig, progress=None) -> dict:
    """Train the decision role with GRPO on labelled windows: accuracy and format rewards.

    Test accuracy is measured every ``eval_steps``; returns the run summary with what was saved.
    """
    t0 = time.perf_counter()
    device, resume, out = start_run(cfg, ("metrics.jsonl", "evals.jsonl"))
    rows = decision_rows(cfg.dataset, cfg.windows, cfg.rag_k, cfg.rag_dir, cfg.seed)
    test = spread(read_jsonl(cfg.test_dataset), cfg.eval_windows)

    def eval_fn(backend):
        rep = run_eval_decision(DecisionJudge(backend, _opts(cfg)), test)
        return {"accuracy_pct": rep["accuracy_pct"], "extraction_failures": rep["extraction_failures"],
                "always_false_pct": rep["always_false_baseline_pct"], "cases": rep["cases"]}

    summary, trainer, tok = _fit(cfg, rows, [AccuracyReward(), FormatReward(DECISION_TAGS)], device, resume,
                                 progress, eval_fn, {})
    summary |= {"rows": len(rows), "wall_seconds": round(time.perf_counter() - t0, 1)}
    return save_final(trainer, tok, cfg, summary) | summary
