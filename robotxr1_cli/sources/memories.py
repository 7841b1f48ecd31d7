"""``memories[:varied]``: the teacher that answers as the paper's GPT-4o did, from the retrieved memories' words."""

from __future__ import annotations

import random
import re

from robotxr1_cli.env.behaviours import BehaviourPrompt, guess_behaviour
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.llm.rag import Retriever, load_retriever
from robotxr1_cli.params import BY_NAME, DEFAULTS, clamp
from robotxr1_cli.sources.base import _Fixed

_EXAMPLE = re.compile(r"\b([a-z_]+) = (-?\d+(?:\.\d+)?)\b")  # "for example v_max = -1"
_TARGET = re.compile(r"\b(v_min|v_max) = target(?: - (\d+(?:\.\d+)?))?")  # "v_min = target - 0.1"
_MOVE = re.compile(r"\b(lower|raise|raising|narrow)\s+([a-z_]+)(?:[^.;]*?\(([^)]*)\))?", re.I)
_NUMS = re.compile(r"-?\d+(?:\.\d+)?")

# The memories' words give a direction ("lower", "raise") and sometimes an example; where they give no amount, the
# teacher takes one a reader would: clearly away from the default, still inside the schema after clamping. ``middle``
# is what the plain teacher answers; ``varied`` draws inside the range instead (one reproducible draw per prompt).
EXAMPLE_SPREAD = (0.5, 1.5)  # "for example X = v" / "narrow X (v)": middle v, varied v x 0.5 .. v x 1.5
LOWER_UNSAID = (0.1, 0.3, 0.5)  # "lower X" with no number: varied default x 0.1 .. 0.5, middle default x 0.3
TOWARDS_SHARE = 0.3  # "lower X towards N": middle N, varied N .. N + 0.3 x (default - N)
RAISE_UNSAID = (2.0, 3.0, 4.0)  # "raise X" with no number: varied default x 2 .. 4, middle default x 3
RAISE_UP_TO_FLOOR = 0.25  # "raise X (up to N)": varied max(default, N / 4) .. N, middle N
TARGET_SPREAD = 5.0  # "v_min = target - o": middle ref - o, varied ref - o .. ref - 5 o
SPEED_WINDOW = 0.1  # a requested speed without a memory's window: v_min = ref - 0.1, v_max = ref


class MemoriesTeacher(_Fixed):
    """``--teacher memories``: answers as the paper's GPT-4o did, plausibly and unoptimised.

    It reads the two best-retrieved memories that are about what the instruction asks (by their titles)
    and applies the moves their own words state:
    "set v_max to ... (for example v_max = -1)" sets it; "lower alat_max (for example 2 to 4)" takes
    the middle of the example, "raise qv" without one triples the default; a requested speed fixes the
    speed window the memory describes ("v_min = target - 0.1 and v_max = target"). Nothing is rolled
    out: what these answers score is what SFT alone can learn, and what GRPO has left to improve.
    """

    top = 2

    def __init__(self, rag_dir=None, varied: bool = False, seed: int = 0):
        self.rag_dir = rag_dir
        self.varied = varied
        self.seed = seed
        self.name = "memories:varied" if varied else "memories"
        self._retriever: Retriever | None = None

    # what the instruction asks for decides which memories are about it (as a reader would skip the rest)
    TOPICS = {"centerline": ("centerline", "walls", "heading"), "speed": ("speed", "acceleration limits"),
              "reverse": ("revers",), "smooth": ("smooth", "jerk", "lateral acceleration", "acceleration limits")}

    def memories(self, instruction: str) -> list[str]:
        """The best two of the top eight retrieved memories whose titles are on the instruction's topic (else any)."""
        if self._retriever is None:
            self._retriever = load_retriever("mpc", self.rag_dir)
        found = self._retriever.top_k_batch([instruction], 8)[0]
        try:
            topics = self.TOPICS[guess_behaviour(instruction)[0]]
        except BadConfig:
            return found[: self.top]
        on_topic = [m for m in found if any(w in m.split(":", 1)[0].lower() for w in topics)]
        return (on_topic or found)[: self.top]

    def params_for_text(self, instruction: str, ref: float | None, memories: list[str] | None = None) -> dict:
        # varied: one reproducible draw per instruction; otherwise every range gives its middle
        """The parameters the memories' words give for ``instruction``, clamped into range.

        A requested speed ``ref`` (m/s) sets v_max to it and v_min just below. ``varied`` draws each unstated amount
        reproducibly inside its range; otherwise the middle is taken.
        """
        rng = random.Random(f"{self.seed}:{instruction}:{ref}") if self.varied else None

        def pick(lo: float, hi: float) -> float:
            lo, hi = min(lo, hi), max(lo, hi)
            return round(rng.uniform(lo, hi), 1) if rng else (lo + hi) / 2

        out: dict[str, float] = {}
        for mem in (memories if memories is not None else self.memories(instruction))[: self.top]:
            low = mem.replace("\u2212", "-")
            for name, offset in _TARGET.findall(low):
                if ref is not None and name in BY_NAME:
                    off = float(offset or 0.0)
                    out[name] = round(ref - (pick(off, TARGET_SPREAD * off) if rng and off else off), 2)
            for verb, name, example in _MOVE.findall(low):
                if name not in BY_NAME or name in out:
                    continue
                nums = [float(x) for x in _NUMS.findall(example or "")]
                d = DEFAULTS[name]
                if verb.lower() == "narrow" and nums:
                    out[name] = pick(nums[0] * EXAMPLE_SPREAD[0], nums[0] * EXAMPLE_SPREAD[1]) if rng else nums[0]
                elif verb.lower() == "lower":
                    if len(nums) >= 2:
                        out[name] = pick(nums[0], nums[1])
                    elif nums:  # "towards 0"
                        out[name] = pick(nums[0], nums[0] + TOWARDS_SHARE * (d - nums[0])) if rng else nums[0]
                    else:
                        lo, mid, hi = LOWER_UNSAID
                        out[name] = pick(d * lo, d * hi) if rng else d * mid
                elif nums:  # "raise X (up to N)" or "(A to B)"
                    floor = min(nums) if len(nums) > 1 else max(d, max(nums) * RAISE_UP_TO_FLOOR)
                    out[name] = pick(floor, max(nums)) if rng else max(nums)
                else:
                    lo, mid, hi = RAISE_UNSAID
                    out[name] = pick(d * lo, d * hi) if rng and d else (d * mid if d else 1.0)
            for name, value in _EXAMPLE.findall(low):
                if name in BY_NAME and name not in out:
                    v = float(value)
                    out[name] = pick(v * EXAMPLE_SPREAD[0], v * EXAMPLE_SPREAD[1]) if rng else v
        if ref is not None:  # a requested speed bounds the speed, whatever else the memories said
            out["v_max"] = ref
            out["v_min"] = out.get("v_min", ref - SPEED_WINDOW) if rng else ref - SPEED_WINDOW
        out = {k: clamp(k, v) for k, v in out.items()}
        if out.get("v_min", DEFAULTS["v_min"]) > out.get("v_max", DEFAULTS["v_max"]):
            out["v_min"] = out.get("v_max", DEFAULTS["v_max"])
        return out

    def params_for(self, prompt: BehaviourPrompt) -> dict:
        """``params_for_text`` of the prompt, with its reference as the requested speed for ``speed`` prompts only."""
        return self.params_for_text(prompt.prompt, prompt.reference if prompt.behaviour == "speed" else None)
