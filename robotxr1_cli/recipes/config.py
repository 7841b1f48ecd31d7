"""The tiny pipeline's settings, every one of them in one dataclass, and its named budgets."""

from __future__ import annotations

from dataclasses import dataclass

from robotxr1_cli.errors import BadConfig


@dataclass
class PipelineConfig:
    """Every setting of ``rxr tiny-pipeline``. How the GRPO settings were chosen (on the training tracks, never on
    B'): docs/results/tiny-pipeline.md."""

    out: str = "runs/tiny-pipeline"
    seeds: tuple[int, ...] = (0, 1)
    rag_k: int = 2  # memories in the real prompt (the paper's 5 cost the CPU budget prompt length)
    per_behaviour: int = 100  # MPC SFT instructions per behaviour
    decision_windows: int = 60  # decision SFT windows (x 8 instructions)
    sft_short_steps: int = 300
    sft_steps: int = 500
    sft_short_learning_rate: float = 2e-3  # full fine-tuning of a model trained from scratch learns the format fast
    sft_learning_rate: float = 1e-3
    grpo_mpc_steps: int = 100
    grpo_decision_steps: int = 60
    grpo_prompts_per_step: int = 4  # grpo-mpc: prompts (x 4 answers) per step, so each step sees most behaviours
    grpo_learning_rate: float = 2e-4  # grpo-mpc, chosen on the greedy training-track check
    grpo_beta: float = 0.04  # grpo-mpc: KL weight towards the SFT model (without it lr 2e-4 broke the answers)
    teacher: str = "memories"  # the ranges' middles; "memories:varied" draws each value inside its range; "upstream":
    # the paper's own MPC SFT data (GPT-4o's 150 answers; the decision data stays the rules')
    grpo_tracks: str = "circle,oval"  # Circle alone ranks smoothing answers below doing nothing
    check_per_behaviour: int = 5  # training-track check: generated phrasings per behaviour (greedy; the training objective)
    eval_windows: int = 12  # decision test windows per evaluation (x 8 instructions)
    completion_tokens: int = 160  # the memories teacher's answers run to about 120 tokens
    eval_protocol: str = "paper"  # eval-control's protocol for B' and the training-track checks (the report's was "train")

    @classmethod
    def for_budget(cls, budget: str = "full", **fields) -> PipelineConfig:
        """The defaults of a named budget (``full``: the report's; ``smoke``: every stage in a few minutes), then fields."""
        if budget not in BUDGETS:
            raise BadConfig(f"unknown budget '{budget}'; use one of {', '.join(BUDGETS)}")
        return cls(**{**BUDGETS[budget], **{k: v for k, v in fields.items() if v is not None}})


# ``smoke`` runs every stage and writes every table, with numbers that mean nothing: a check that the recipe works
BUDGETS: dict[str, dict] = {
    "full": {},
    "smoke": {"seeds": (0,), "sft_short_steps": 2, "sft_steps": 2, "grpo_mpc_steps": 2, "grpo_decision_steps": 2,
              "eval_windows": 2, "per_behaviour": 3, "decision_windows": 2, "completion_tokens": 16,
              "grpo_prompts_per_step": 1, "check_per_behaviour": 1},
}
