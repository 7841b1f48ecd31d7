"""The tiny pipeline's and the tiny judge's settings, each in one dataclass, the two recipes and the named budgets.

The fields a command exposes are declared with ``opt`` (their help text and flag live here only) and listed in
``CLI_OPTIONS``; ``cli/recipes_cmd.py`` builds ``rxr tiny-pipeline`` and ``rxr tiny-judge`` from them. This module
stays light (no numpy): ``rxr --help`` imports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.train.config import opt, track_list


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

    CLI_OPTIONS: ClassVar[tuple[str, ...]] = (
        "out", "recipes", "seeds", "teacher", "grpo_tracks", "oracle_track", "validation_tracks", "grpo_mpc_steps",
        "grpo_decision_steps", "sft_steps", "decision_sft_steps", "decision_sft_windows", "decision_reasoning", "verify",
        "publish")

    out: str = opt("runs/tiny-pipeline", "Run folder; results.json and report.md are written there.")
    recipes: tuple[str, ...] = opt(("paper", "rxr"), "paper (the paper's own SFT data, GRPO on Circle), rxr (rxr's "
                                   "best, chosen on validation) or both, comma-separated.")
    seeds: tuple[int, ...] = opt((0, 1, 2), "GRPO seeds, comma-separated; the report gives mean ± sd (each "
                                 "teacher's SFT is one run).")
    teacher: str | None = opt(None, "Override every recipe's MPC SFT teacher: upstream (GPT-4o's answers, shipped in "
                              "datasets/upstream_sft), memories, memories:varied, oracle (the oracle of --oracle-track) "
                              "or oracle:FILE.json.")
    grpo_tracks: str | None = opt(None, "Override every recipe's grpo-mpc tracks, comma-separated; family:NAME:K adds "
                                  "K generated tracks (never the Grand Tour or a validation track).")
    rag_k: int = 2  # memories in the real prompt (the paper's 5 cost the CPU budget prompt length)
    per_behaviour: int = 100  # MPC SFT instructions per behaviour (memories and oracle teachers)
    decision_windows: int = 60  # decision SFT windows (x 8 instructions)
    sft_short_steps: int = 80
    sft_steps: int = opt(120, "SFT steps on the real prompt (after the short-prompt stage).")
    sft_short_learning_rate: float = 2e-3  # full fine-tuning of a model trained from scratch learns the format fast
    sft_learning_rate: float = 1e-3
    grpo_mpc_steps: int = opt(10, "grpo-mpc steps per recipe and seed (the hour's budget: about 25 s a "
                              "step, two trainers side by side).")
    grpo_decision_steps: int = opt(8, "grpo-decision steps per seed.")
    # The judge's own SFT stage: the shared SFT model trained further on decision rows only, for the decision role
    # (the drivers keep the shared SFT); its step count was chosen on the validation windows
    # (docs/results/notes-tiny-pipeline.md)
    decision_sft_steps: int = opt(150, "Steps of the judges' own SFT stage (decision rows only, from the shared SFT); "
                                  "0 turns it off.")
    decision_sft_windows: int = opt(200, "Decision windows of that stage (x 8 instructions), spread over the train set.")
    # How that stage's answers reason (labels.explain): rules (the numbers each rule computes), columns (the values
    # it reads, copied from the table, first) or rule-only (no number); chosen on the validation windows
    # (docs/results/notes-tiny-pipeline.md)
    decision_reasoning: str = opt("rules", "How the judge stage's SFT answers reason: rules (the numbers each rule "
                                  "computes), columns (the table values each rule reads, then the numbers), "
                                  "rule-only (no number) or compare (each number's side of its threshold; not tried in "
                                  "this recipe). On validation none of the first three beat each instruction's "
                                  "majority label, "
                                  "so rules, the only one that reads the state, stays (docs/training.md).")
    # Each instruction's True and False rows equally often in that stage (the minority repeated; datagen.sft
    # balance_labels): off in the hour (docs/results/tiny-judge-calibrated/notes.md)
    decision_balance: bool = False
    grpo_prompts_per_step: int = 4  # grpo-mpc: prompts (x 4 answers) per step, so each step sees most behaviours
    grpo_learning_rate: float = 2e-4  # grpo-mpc, chosen on the greedy training-track check
    grpo_beta: float = 0.04  # grpo-mpc: KL weight towards the SFT model (without it lr 2e-4 broke the answers)
    smooth_metric: str = "E_S_imu"  # the training reward's E_S (rxr bench smooth-reward); evaluation keeps E_S
    oracle_track: str = opt("oval", "The oracle teacher's track (never the Grand Tour).")
    validation_tracks: str = opt("family:mixed:1:100", "The held-out validation tracks (the first also gives the "
                                 "decision validation windows); never trained on, never B'.")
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
    verify: bool = opt(True, "Drive B' again with the digital twin for the Q5_K_M drivers (their own row).",
                       "--verify/--no-verify")
    publish: str | None = opt(None, "Also write tiny-pipeline.md and tiny-pipeline.json into this folder (make "
                              "tiny-pipeline: docs/results).")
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
        from robotxr1_cli.datagen.labels import REASONING
        from robotxr1_cli.env.families import ensure
        from robotxr1_cli.env.tracks import find_track_file
        from robotxr1_cli.train.config import GRPOMPCConfig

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


@dataclass
class JudgeConfig:
    """Every setting of ``rxr tiny-judge``; the defaults spend about an hour on 2 cores."""

    CLI_OPTIONS: ClassVar[tuple[str, ...]] = (
        "out", "sft", "steps", "windows", "save_every", "seeds", "grpo_decision_steps", "reasoning", "balance",
        "calibrate_steps", "calibrate_lr", "calibrate_every", "validation_track", "validation_per_style", "eval_windows",
        "publish")

    out: str = opt("runs/tiny-judge", "Run folder; results.json and report.md are written there.")
    sft: str | None = opt(None, "The shared SFT model the judge stage starts from: a tiny-pipeline run's upstream/sft "
                          "folder. Left out: the tiny model and that SFT are built here first (about 7 minutes on 2 "
                          "cores).")
    steps: int = opt(800, "Steps of the judge's own SFT stage (decision rows only); 800 x 8 rows is one pass over 800 "
                     "windows x 8 instructions.")
    windows: int = opt(800, "Decision windows of that stage, spread over the shipped train set (it holds 800).",
                       "--decision-sft-windows")
    save_every: int = opt(200, "A checkpoint every N steps; each is judged on the validation windows and the best one "
                          "goes on.")
    seeds: tuple[int, ...] = opt((0, 1, 2), "grpo-decision seeds, comma-separated; the best on validation is tested.")
    grpo_decision_steps: int = opt(8, "grpo-decision steps per seed.")
    reasoning: str = opt("rules", "How the judge stage's answers reason: rules, columns, rule-only or compare "
                         "(docs/data.md).")
    # The judge stage sees each instruction's True and False rows equally often, then calibration relearns the labels'
    # prior on the rows as they come (chosen on validation: docs/results/tiny-judge-calibrated/notes.md)
    balance: bool = opt(True, "Give the judge stage each instruction's True and False rows equally often (the minority "
                        "repeated); without it six instructions are True in one window of eight. --no-balance needs "
                        "--calibrate-steps 0.", "--balance/--no-balance")
    calibrate_steps: int = opt(200, "After the balanced stage: this many steps more on the natural rows, so the judge "
                               "relearns each instruction's label prior; its checkpoints are candidates too. 0: none.")
    calibrate_lr: float = opt(2e-4, "Learning rate of that calibration stage (the tiny model's 10 warm-up steps, "
                              "linear decay).")
    calibrate_every: int = opt(50, "A checkpoint every N calibration steps, each judged on the validation windows.")
    validation_track: str = opt("family:mixed:1:100", "The held-out track the validation windows are driven on (never "
                                "the Grand Tour).")
    validation_per_style: int = opt(6, "Validation windows per driving style (8 styles).")
    eval_windows: int | None = opt(None, "Use N of the 200 test windows (a quick check; the paper's comparison needs "
                                   "all 200).")
    quant: str = "q5_k_m"  # the judges as deploy-chat runs them
    sft_short_steps: int = 80  # the shared SFT built here (no --sft): the hour's two steps
    sft_steps: int = 120
    publish: str | None = opt(None, "Also write tiny-judge.md and tiny-judge.json into this folder "
                              "(docs/results/tiny-judge).")
    command: str = field(default="", repr=False)

    def pipeline(self) -> PipelineConfig:
        """The tiny pipeline's settings with this run's judge budget (the data, SFT and grpo-decision they name)."""
        return PipelineConfig(out=self.out, seeds=self.seeds, sft_short_steps=self.sft_short_steps,
                              sft_steps=self.sft_steps, decision_sft_steps=self.steps,
                              decision_sft_windows=self.windows, decision_reasoning=self.reasoning,
                              decision_balance=self.balance,
                              grpo_decision_steps=self.grpo_decision_steps, validation_tracks=self.validation_track,
                              decision_validation_per_style=self.validation_per_style, eval_windows=self.eval_windows)

    def check(self, resume: bool = False) -> None:
        """Bad budgets, seeds, reasoning, tracks and a missing SFT model fail before anything trains; so does an
        --out that holds an earlier run, unless ``resume`` goes on with it."""
        from robotxr1_cli.datagen.labels import REASONING
        from robotxr1_cli.env.families import ensure
        from robotxr1_cli.env.tracks import find_track_file

        if self.steps < 1 or self.windows < 1 or self.save_every < 1 or self.grpo_decision_steps < 1:
            raise BadConfig("--steps, --decision-sft-windows, --save-every and --grpo-decision-steps must each be at least 1")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise BadConfig("--seeds needs at least one seed, each once")
        if self.reasoning not in REASONING:
            raise BadConfig(f"--reasoning '{self.reasoning}': use one of {', '.join(REASONING)}")
        if self.calibrate_steps < 0 or self.calibrate_every < 1 or self.calibrate_lr <= 0:
            raise BadConfig("--calibrate-steps must be 0 or more, --calibrate-every at least 1, --calibrate-lr above 0")
        if self.calibrate_steps and not self.balance:
            raise BadConfig("--calibrate-steps continues a balanced judge stage on the natural rows: add --balance, "
                            "or give --calibrate-steps 0 with --no-balance")
        if self.validation_per_style < 1:
            raise BadConfig("--validation-per-style must be at least 1: the checkpoint and the seed are chosen there")
        if self.quant not in ("q5_k_m", "f32"):
            raise BadConfig(f"--quant '{self.quant}': use q5_k_m or f32")
        val = track_list(self.validation_track)
        if len(val) != 1 or val[0] == "grand_tour":
            raise BadConfig(f"--validation-track '{self.validation_track}': name one held-out track, not the Grand Tour")
        ensure(val)
        find_track_file(val[0])
        if (Path(self.out) / "decision" / "sft" / "checkpoints").is_dir() and not resume:
            raise BadConfig(f"--out {self.out} holds an earlier tiny-judge run; pass --resume to go on with it, choose "
                            "another --out, or remove it")
        if self.sft and not (Path(self.sft) / "config.json").is_file():
            raise BadConfig(f"--sft {self.sft}: no model there (config.json); give a tiny-pipeline run's "
                            "upstream/sft folder, or leave --sft out to build one")
