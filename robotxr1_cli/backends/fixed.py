"""Fixed-parameter "models": the default baseline and hand-written parameter files.

A params file maps each behaviour to a parameter dict::

    {"centerline": {"qn": 0, "track_safety_margin": 0.9},
     "speed": {"v_min": "ref-0.1", "v_max": "ref"},
     "reverse": {"v_min": -2, "v_max": -1},
     "smooth": {"v_max": 2.0}}

A value is a number or, for prompts with a reference (the requested speed),
the string ``ref``, ``ref+X`` or ``ref-X``. Nothing in the file is evaluated
as code; names and ranges are checked against the parameter schema.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from robotxr1_cli.behaviours import BEHAVIOURS, BehaviourPrompt
from robotxr1_cli.errors import BadParams, BadConfig
from robotxr1_cli.params import BY_NAME, clamp, validate

_REF = re.compile(r"^\s*ref\s*(?:([+-])\s*(\d+(?:\.\d+)?))?\s*$")


class DefaultParams:
    name = "default"

    def params_for(self, prompt: BehaviourPrompt) -> dict:
        return {}


class ParamsFile:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.name = f"params:{self.path}"
        try:
            raw = json.loads(self.path.read_text())
        except FileNotFoundError:
            raise BadConfig(f"params file {self.path} not found") from None
        except json.JSONDecodeError as e:
            raise BadConfig(f"params file {self.path} is not valid JSON: {e}") from None
        if not isinstance(raw, dict):
            raise BadConfig(f"params file {self.path}: expected an object of behaviour -> parameters")
        raw = {k: v for k, v in raw.items() if not k.startswith("_")}  # "_comment" keys
        unknown = set(raw) - set(BEHAVIOURS)
        if unknown:
            raise BadConfig(f"params file {self.path}: unknown behaviours {sorted(unknown)}; use {', '.join(BEHAVIOURS)}")
        for b, p in raw.items():
            if not isinstance(p, dict):
                raise BadConfig(f"params file {self.path}: '{b}' must map parameter names to values")
            for k, v in p.items():
                if k not in BY_NAME:
                    validate({k: 0})  # raises with the list of valid names
                if isinstance(v, str) and not _REF.match(v):
                    raise BadParams(f"params file {self.path}: {b}.{k} = {v!r}; use a number or 'ref', 'ref+X', 'ref-X'")
            validate({k: v for k, v in p.items() if not isinstance(v, str)})
        self.table = raw

    def params_for(self, prompt: BehaviourPrompt) -> dict:
        out = {}
        for k, v in self.table.get(prompt.behaviour, {}).items():
            if isinstance(v, str):
                sign, num = _REF.match(v).groups()
                v = prompt.reference + (float(num) if sign == "+" else -float(num) if sign == "-" else 0.0)
                v = clamp(k, v)
            out[k] = float(v)
        return out


def resolve_fixed(spec: str, track: str = "grand_tour"):
    """``default``, ``params:FILE`` or ``oracle[:FILE]`` (default: the cached oracle of ``track``)."""
    if spec == "default":
        return DefaultParams()
    if spec.startswith("params:"):
        return ParamsFile(spec[len("params:"):])
    if spec == "oracle" or spec.startswith("oracle:"):
        from robotxr1_cli.oracle import OracleParams

        return OracleParams(spec[len("oracle:"):] or None, track=track)
    raise BadConfig(f"unknown --model '{spec}'; use 'default', 'params:FILE.json' or 'oracle[:FILE.json]'")
