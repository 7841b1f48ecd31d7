"""The one schema of the 11 online-tunable MPC parameters.

The MPC, the prompts, the parser and the grammar all read this table, so a
name, range or default is changed here and nowhere else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from robotxr1_cli.errors import BadParams


@dataclass(frozen=True)
class ParamSpec:
    """One tunable MPC parameter: its name, range, default, meaning (units in the text) and accepted aliases."""

    name: str
    low: float
    high: float
    default: float
    meaning: str
    aliases: tuple[str, ...] = ()


SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec("qv", 0, 100, 10, "weight on tracking the reference speed", ("q_v", "weight_qv", "w_v")),
    ParamSpec("qn", 0, 100, 20, "weight on the lateral offset from the racing line", ("q_n", "weight_qn", "w_n")),
    ParamSpec("qalpha", 0, 100, 7, "weight on the heading error to the racing line", ("q_alpha", "weight_qalpha", "qa")),
    ParamSpec("qac", 0, 1, 0.01, "weight on acceleration (penalises speed changes)", ("q_ac", "weight_qac", "q_acc")),
    ParamSpec("qddelta", 0, 100, 0.1, "weight on steering rate (penalises fast steering)", ("q_ddelta", "weight_qddelta")),
    ParamSpec("alat_max", 0, 20, 10, "maximum lateral acceleration [m/s^2]", ("a_lat_max", "alat")),
    ParamSpec("a_min", -20, 0, -10, "minimum (braking) acceleration [m/s^2]", ("amin", "acc_min")),
    ParamSpec("a_max", 0, 20, 10, "maximum acceleration [m/s^2]", ("amax", "acc_max")),
    ParamSpec("v_min", -2, 5, 1, "minimum speed [m/s]; negative allows reversing", ("vmin", "min_speed")),
    ParamSpec("v_max", -1, 12, 12, "maximum speed [m/s]; negative forces reversing", ("vmax", "max_speed")),
    ParamSpec("track_safety_margin", 0, 1, 0.3, "boundary inflation: keep this far from the walls [m]",
              ("boundary_inflation", "safety_margin", "margin", "track_margin")),
)
# The defaults are what the car runs with: upstream's DEFAULT_MPC_PARAMS (LLMxRobot llm_mpc.py), the
# race stack's kinematic MPC settings. Names upstream's MPC has and this one lacks; the parser drops them
# and says so.
UPSTREAM_ONLY: dict[str, str] = {
    "qadv": "weight on progress",
    "dv_min": "bound on the speed's rate of change",
    "dv_max": "bound on the speed's rate of change",
    "ddelta_min": "bound on the steering rate",
    "ddelta_max": "bound on the steering rate",
}

NAMES: tuple[str, ...] = tuple(p.name for p in SCHEMA)
BY_NAME: dict[str, ParamSpec] = {p.name: p for p in SCHEMA}
DEFAULTS: dict[str, float] = {p.name: float(p.default) for p in SCHEMA}
ALIASES: dict[str, str] = {a: p.name for p in SCHEMA for a in p.aliases}


def validate(params: Mapping[str, float], *, partial: bool = True) -> dict[str, float]:
    """Check names and ranges strictly (user input); return a full parameter dict.

    ``partial`` fills missing names with defaults. Raises BadParams naming the
    offending key and its range.
    """
    out = dict(DEFAULTS)
    for key, value in params.items():
        if key not in BY_NAME:
            hint = f" (did you mean '{ALIASES[key]}'?)" if key in ALIASES else ""
            raise BadParams(f"unknown MPC parameter '{key}'{hint}; valid names: {', '.join(NAMES)}")
        spec = BY_NAME[key]
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise BadParams(f"parameter '{key}' must be a number, got {value!r}") from None
        if not math.isfinite(v) or not (spec.low <= v <= spec.high):
            raise BadParams(f"parameter '{key}' = {value!r} is outside its range [{spec.low}, {spec.high}]")
        out[key] = v
    if not partial and set(params) != set(NAMES):
        missing = sorted(set(NAMES) - set(params))
        raise BadParams(f"missing MPC parameters: {', '.join(missing)}")
    return out


def round_for_text(x: float) -> float:
    """A parameter value as an answer writes it: two decimals below 10, one above."""
    return float(f"{x:.2f}") if abs(x) < 10 else float(f"{x:.1f}")


def clamp(name: str, value: float) -> float:
    """``value`` clipped into the range of the parameter ``name``."""
    spec = BY_NAME[name]
    return min(max(float(value), spec.low), spec.high)


def param_key(params: Mapping[str, float]) -> str:
    """One string per distinct parameter set, whatever the order of its keys (for caches and de-duplication)."""
    return repr(sorted(params.items()))
