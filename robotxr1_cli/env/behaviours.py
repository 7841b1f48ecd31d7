"""Behaviour sets: B (training, Circle) and B' (evaluation, Grand Tour), and what an instruction asks for.

Plain data and words only (no numpy, no CasADi): the language-model layer
reads these prompts without loading the driving stack. The metrics that
score a behaviour live in ``env.metrics``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from robotxr1_cli.errors import BadConfig, BadData
from robotxr1_cli.paths import DATASETS_DIR

BEHAVIOURS = ("centerline", "speed", "reverse", "smooth")
METRIC_OF = {"centerline": "E_C", "speed": "E_V", "reverse": "E_R", "smooth": "E_S"}
SETS_DIR = DATASETS_DIR / "behaviours"
SETS = {"B": SETS_DIR / "train_circle.json", "B'": SETS_DIR / "eval_grand_tour.json"}
SET_FOR_TRACK = {"circle": "B", "grand_tour": "B'"}


def default_reference(behaviour: str, ref: float | None = None) -> float:
    """A prompt's reference: the requested speed for ``speed``, else -1 for ``reverse`` (E_R's sign) and 0."""
    if behaviour == "speed" and ref is not None:
        return float(ref)
    return -1.0 if behaviour == "reverse" else 0.0


@dataclass(frozen=True)
class BehaviourPrompt:
    """One instruction of a behaviour set: its behaviour, metric, reference (m/s or 0) and wording.

    ``paper_default_error`` is the default parameters' error the paper reports for it, where known.
    """

    behaviour: str
    metric: str
    reference: float
    prompt: str
    paper_default_error: float | None = None


def load_set(name_or_path: str) -> list[BehaviourPrompt]:
    """The prompts of behaviour set B, B' or a JSON file; BadData if it is missing or a prompt is malformed."""
    path = SETS.get(name_or_path) or Path(name_or_path)
    try:
        raw = json.loads(Path(path).read_text())
        items = raw["prompts"] if isinstance(raw, dict) else raw
        out = [BehaviourPrompt(p["behaviour"], p["metric"], float(p["reference"]), p["prompt"], p.get("paper_default_error")) for p in items]
    except FileNotFoundError:
        raise BadData(f"behaviour set '{name_or_path}' not found; use B, B' or a JSON file") from None
    except (KeyError, TypeError, ValueError, json.JSONDecodeError) as e:
        raise BadData(f"{path}: not a behaviour set ({e}); each prompt needs behaviour, metric, reference, prompt") from None
    for p in out:
        if p.behaviour not in BEHAVIOURS or METRIC_OF[p.behaviour] != p.metric:
            raise BadData(f"{path}: prompt '{p.prompt}' has behaviour {p.behaviour!r} / metric {p.metric!r}; behaviours are {BEHAVIOURS}")
    return out


def set_for_track(track_name: str) -> list[BehaviourPrompt]:
    """B' on the Grand Tour, B on Circle; other tracks get B' phrasings (track-independent metrics)."""
    return load_set(SET_FOR_TRACK.get(track_name, "B'"))


_SPEED = re.compile(r"(-?\d+(?:\.\d+)?)\s*(m/s|meters? per second|metres? per second|mps)")


def requested_speed(instruction: str) -> float | None:
    """The speed an instruction names ("2 m/s", "2.2 meters per second"), if any."""
    m = _SPEED.search(instruction.lower())
    return float(m.group(1)) if m else None


def guess_behaviour(instruction: str) -> tuple[str, float | None]:
    """The behaviour (and requested speed) an instruction most likely asks for, from its words.

    Used where no label exists (``rxr ask --drive``); evaluation sets carry their own labels.
    """
    t = instruction.lower()
    if re.search(r"revers|backward|back (the \w+ )?up|retreat", t):
        return "reverse", -1.0
    speed = requested_speed(t)
    if speed is not None:
        return "speed", speed
    if re.search(r"smooth|jerk|fluid|gentl|comfort|lateral acc", t):
        return "smooth", None
    if re.search(r"cent(er|re)|middle|wall|midline", t):
        return "centerline", None
    raise BadConfig(f"cannot tell which metric '{instruction}' asks for; pass --behaviour centerline|speed|reverse|smooth")


def normalise_instruction(s: str) -> str:
    """Lower case, letters, digits, '.', '/' and single spaces: how held-out phrasings are compared."""
    return re.sub(r"\s+", " ", re.sub(r"[^a-z0-9./ ]", "", s.lower())).strip(" .")


def held_out() -> set[str]:
    """Normalised B' phrasings, which never enter training data."""
    return {normalise_instruction(p.prompt) for p in load_set("B'")}


def is_held_out(text: str) -> bool:
    """True for a B' phrasing (after normalising case and punctuation)."""
    return normalise_instruction(text) in held_out()
