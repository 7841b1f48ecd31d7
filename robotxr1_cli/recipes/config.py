"""The tiny pipeline's settings, every one of them in one dataclass, its two recipes and its named budgets."""

from __future__ import annotations

from dataclasses import dataclass, field

from robotxr1_cli.datagen.labels import REASONING
from robotxr1_cli.errors import BadConfig


@dataclass(frozen=True)
class Recipe:
    """What a recipe trains on: the MPC SFT teacher and the grpo-mpc tracks (the decision data is the rules')."""

    teacher: str  # upstream | memories | memories:varied | oracle[:FILE] (oracle: on oracle_track)
    grpo_tracks: str  # comma-separated, family:NAME:K for generated ones; never the Grand Tour
    about: str = ""


TEACHERS = ("upstream", "memories", "memories:varied", "oracle")  # and oracle:FILE.json
RECIPES: dict[str, Recipe] = {
    # the paper's: its own SFT data (GPT-4o's 150 MPC answers) and GRPO on Circle
    "paper": Recipe("upstream", "circle", "the paper's own SFT data (GPT-4o's answers), GRPO on Circle"),
    # rxr's best: the paper's SFT data too, GRPO on Circle and 4 generated tracks; the teacher and the tracks were
    # chosen on validation tracks (docs/results/notes-tiny-pipeline.md)
    "rxr": Recipe("upstream", "circle,family:mixed:4",
                  "the paper's SFT data, GRPO on Circle and 4 generated tracks (hairpins, chicanes, sweepers)"),
}


@dataclass
class PipelineConfig:
    """Every setting of ``rxr tiny-pipeline``. Which choices were made on validation (a held-out generated family
    and generated phrasings, never B'): docs/results/tiny-pipeline.md."""

    out: str = "runs/tiny-pipeline"
    recipes: tuple[str, ...] = ("paper", "rxr")
    seeds: tuple[int, ...] = (0, 1, 2)  # GRPO seeds (each teacher's SFT is one run)
    teacher: str | None = None  # overrides every recipe's teacher (a validation run of another teacher)
    grpo_tracks: str | None = None  # overrides every recipe's tracks
    rag_k: int = 2  # memories in the real prompt (the paper's 5 cost the CPU budget prompt length)
    per_behaviour: int = 100  # MPC SFT instructions per behaviour (memories and oracle teachers)
    decision_windows: int = 60  # decision SFT windows (x 8 instructions)
    sft_short_steps: int = 80
    sft_steps: int = 120
    sft_short_learning_rate: float = 2e-3  # full fine-tuning of a model trained from scratch learns the format fast
    sft_learning_rate: float = 1e-3
    grpo_mpc_steps: int = 10  # what fits the hour on 2 cores (about 25 s a step, two trainers side by side)
    grpo_decision_steps: int = 8
    # The judge's own SFT stage: the shared SFT model trained further on decision rows only, for the decision role
    # (the drivers keep the shared SFT); its step count was chosen on the validation windows
    # (docs/results/notes-tiny-pipeline.md)
    decision_sft_steps: int = 150
    decision_sft_windows: int = 200  # decision windows of that stage (x 8 instructions), spread over the train set
    # How that stage's answers reason (labels.explain): rules (the numbers each rule computes), columns (the values
    # it reads, copied from the table, first) or rule-only (no number); chosen on the validation windows
    # (docs/results/notes-tiny-pipeline.md)
    decision_reasoning: str = "rules"
    # Each instruction's True and False rows equally often in that stage (the minority repeated; datagen.sft
    # balance_labels): off in the hour (docs/results/tiny-judge-calibrated/notes.md)
    decision_balance: bool = False
    grpo_prompts_per_step: int = 4  # grpo-mpc: prompts (x 4 answers) per step, so each step sees most behaviours
    grpo_learning_rate: float = 2e-4  # grpo-mpc, chosen on the greedy training-track check
    grpo_beta: float = 0.04  # grpo-mpc: KL weight towards the SFT model (without it lr 2e-4 broke the answers)
    smooth_metric: str = "E_S_imu"  # the training reward's E_S (rxr bench smooth-reward); evaluation keeps E_S
    oracle_track: str = "oval"  # the oracle teacher's track (never the Grand Tour)
    validation_tracks: str = "family:mixed:1:100"  # held out: never trained on, never B'
    validation_per_behaviour: int = 5  # generated phrasings per behaviour on each validation track
    eval_windows: int | None = None  # decision test windows (x 8 instructions); None: all 200
    decision_validation_per_style: int = 2  # decision windows per driving style on the first validation track
    # (8 styles): the GRPO seed whose judge is evaluated on the test windows is chosen there
    untrained_windows: int = 12  # the untrained model's decision windows (it writes to the token limit)
    completion_tokens: int = 256  # GPT-4o's answers with their reasoning: median 168, 90 % under 233 tiny-model tokens
    decision_tokens: int = 96  # the rules' decision answers: median 72, at most 79 tiny-model tokens
    decision_quant: str = "q5_k_m"  # the judge evaluated on the test windows: q5_k_m or f32 GGUF (llama.cpp, its
    # answer grammar: what deploy-chat runs), or hf (the Hugging Face model, free decoding)
    eval_protocol: str = "paper"  # eval-control's protocol for B' and validation
    verify: bool = True  # B' of the Q5_K_M drivers again with the digital twin (its own row)
    publish: str | None = None  # a folder for tiny-pipeline.md and tiny-pipeline.json (docs/results)
    command: str = field(default="", repr=False)  # the command line that ran it (for the published files)

    def decision_budget(self) -> int:
        """The decision role's token budget: ``decision_tokens``, or 256 for a judge stage in the columns style
        (its answers take up to 226 tokens)."""
        columns = self.decision_reasoning == "columns" and self.decision_sft_steps > 0
        return max(self.decision_tokens, 256) if columns else self.decision_tokens

    def recipe(self, name: str) -> Recipe:
        """A recipe with this run's overrides."""
        r = RECIPES[name]
        return Recipe(self.teacher or r.teacher, self.grpo_tracks or r.grpo_tracks, r.about)

    def check(self) -> None:
        """Unknown recipes and teachers, empty seeds, unknown tracks and tracks that would train on B' or on a
        validation track fail before anything trains."""
        from robotxr1_cli.env.families import ensure
        from robotxr1_cli.env.tracks import find_track_file
        from robotxr1_cli.train.config import GRPOMPCConfig, track_list

        if not self.recipes or any(r not in RECIPES for r in self.recipes) or len(set(self.recipes)) != len(self.recipes):
            raise BadConfig(f"--recipes '{','.join(self.recipes)}': use paper, rxr or both (paper,rxr)")
        if self.decision_quant not in ("q5_k_m", "f32", "hf"):
            raise BadConfig(f"decision_quant '{self.decision_quant}': use q5_k_m, f32 or hf")
        if self.decision_reasoning not in REASONING:
            raise BadConfig(f"--decision-reasoning '{self.decision_reasoning}': use one of {', '.join(REASONING)}")
        if self.decision_sft_steps < 0 or self.decision_sft_windows < 1:
            raise BadConfig("decision_sft_steps must be at least 0 (0: no judge stage) and decision_sft_windows at least 1")
        if self.decision_validation_per_style < 1:
            raise BadConfig("decision_validation_per_style must be at least 1: the decision seed is chosen on them")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise BadConfig("--seeds needs at least one seed, each once")
        val = track_list(self.validation_tracks)
        if "grand_tour" in val or self.oracle_track == "grand_tour":
            raise BadConfig("the Grand Tour is B': it can be neither a validation track nor the oracle teacher's track")
        ensure(val + (self.oracle_track,))
        for t in val + (self.oracle_track,):
            find_track_file(t)  # an unknown track fails now, naming the known ones
        for name in self.recipes:
            r = self.recipe(name)
            if r.teacher not in TEACHERS and not r.teacher.startswith("oracle:"):
                raise BadConfig(f"--teacher '{r.teacher}': use {', '.join(TEACHERS)} or oracle:FILE.json")
            tracks = track_list(r.grpo_tracks)
            if "grand_tour" in tracks or set(tracks) & set(val):
                raise BadConfig(f"recipe {name}: --grpo-tracks '{r.grpo_tracks}' trains on the Grand Tour or a "
                                "validation track; B' and validation must stay unseen")
            GRPOMPCConfig(track=r.grpo_tracks, smooth_metric=self.smooth_metric).check()  # unknown tracks fail now

    @classmethod
    def for_budget(cls, budget: str = "hour", **fields) -> PipelineConfig:
        """The defaults of a named budget (``hour``: within 60 minutes on 2 cores; ``long``: the same recipes with
        4-5x the SFT and 15-20x the GRPO steps, two validation tracks; ``smoke``: every stage in a few
        minutes), then fields."""
        if budget not in BUDGETS:
            raise BadConfig(f"unknown budget '{budget}'; use one of {', '.join(BUDGETS)}")
        return cls(**{**BUDGETS[budget], **{k: v for k, v in fields.items() if v is not None}})


# ``smoke`` runs every stage and writes every table, with numbers that mean nothing: a check that the recipe works
BUDGETS: dict[str, dict] = {
    "hour": {},
    "long": {"sft_short_steps": 300, "sft_steps": 600, "grpo_mpc_steps": 200, "grpo_decision_steps": 120,
             "decision_sft_steps": 600, "decision_sft_windows": 800, "decision_validation_per_style": 6,
             "validation_tracks": "family:mixed:2:100"},
    "smoke": {"seeds": (0,), "sft_short_steps": 2, "sft_steps": 2, "grpo_mpc_steps": 2, "grpo_decision_steps": 2,
              "decision_sft_steps": 2, "decision_sft_windows": 2, "eval_windows": 2, "untrained_windows": 1,
              "per_behaviour": 3, "decision_windows": 2,
              "completion_tokens": 16, "grpo_prompts_per_step": 1, "validation_tracks": "family:mixed:1:100",
              "validation_per_behaviour": 1, "decision_validation_per_style": 1},
}
