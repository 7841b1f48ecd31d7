"""One instruction rolled out: which metric it asks for, the default and the proposed parameters driven, scored.

What ``rxr ask --drive`` prints, and the scoring a chat session with the
car reuses.
"""

from __future__ import annotations

from dataclasses import dataclass

from robotxr1_cli.env.behaviours import METRIC_OF, BehaviourPrompt, default_reference, guess_behaviour
from robotxr1_cli.env.metrics import improvement, prompt_error
from robotxr1_cli.env.pool import rollout_many
from robotxr1_cli.env.rollout import RolloutConfig, RolloutResult
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.errors import BadConfig


@dataclass
class DriveScore:
    """One instruction driven: prompt, track, the default's and the proposed parameters' error, improvement (%)."""

    prompt: BehaviourPrompt
    track: str
    baseline: float
    error: float
    improvement_pct: float
    result: RolloutResult


def behaviour_prompt(instruction: str, behaviour: str | None = None, speed: float | None = None) -> BehaviourPrompt:
    """The instruction as a behaviour prompt: its metric from ``behaviour`` or from its words, its requested speed."""
    b, ref = guess_behaviour(instruction) if behaviour is None else (behaviour, None)
    if b not in METRIC_OF:
        raise BadConfig(f"unknown --behaviour '{b}'; use centerline, speed, reverse or smooth")
    ref = speed if speed is not None else ref
    if b == "speed" and ref is None:
        raise BadConfig("the speed metric needs a requested speed: pass --speed")
    return BehaviourPrompt(b, METRIC_OF[b], ref if ref is not None else default_reference(b), instruction)


def score_instruction(params: dict, prompt: BehaviourPrompt, track: str = "grand_tour",
                      workers: int | None = None) -> DriveScore:
    """Roll out the default and ``params`` under the standard protocol and score the prompt's metric."""
    trk = load_track(track)
    base, res = rollout_many(RolloutConfig(track=track), [({}, None), (params, None)], workers, keep_trace=True)
    e0, e1 = prompt_error(base, prompt, trk), prompt_error(res, prompt, trk)
    return DriveScore(prompt, track, e0, e1, improvement(e0, e1), res)
