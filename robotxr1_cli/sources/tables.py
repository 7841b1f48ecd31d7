"""The fixed parameter tables: ``default``, ``params:FILE.json`` and ``oracle[:FILE.json]`` (with where oracle results live)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from robotxr1_cli.env.behaviours import BEHAVIOURS, BehaviourPrompt
from robotxr1_cli.errors import BadConfig, BadData, BadParams
from robotxr1_cli.files import read_config_file
from robotxr1_cli.params import BY_NAME, DEFAULTS, clamp, validate
from robotxr1_cli.paths import DATASETS_DIR, rxr_home
from robotxr1_cli.sources.base import _Fixed

_REF = re.compile(r"^\s*ref\s*(?:([+-])\s*(\d+(?:\.\d+)?))?\s*$")


class DefaultParams(_Fixed):
    """``default``: no change, the baseline every improvement is measured against."""

    name = "default"

    def params_for(self, prompt: BehaviourPrompt) -> dict:
        return {}


class ParamsFile(_Fixed):
    """``params:FILE.json``: a hand-written parameter table per behaviour."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.name = f"params:{self.path}"
        raw = read_config_file(self.path, "params file", fmt="json")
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
        """The file's parameters for the prompt's behaviour; ``ref``, ``ref+X``, ``ref-X`` resolved and clamped."""
        out = {}
        for k, v in self.table.get(prompt.behaviour, {}).items():
            if isinstance(v, str):
                m = _REF.match(v)
                assert m is not None, "checked when the file was read"
                sign, num = m.groups()
                v = prompt.reference + (float(num) if sign == "+" else -float(num) if sign == "-" else 0.0)
                v = clamp(k, v)
            out[k] = float(v)
        return out


class OracleParams(_Fixed):
    """``--model oracle[:FILE]``: the cached best parameters; speeds interpolated between grid points."""

    def __init__(self, path: str | Path | None = None, track: str = "grand_tour"):
        self.path = Path(path) if path else find_oracle(track)
        self.name = f"oracle:{self.path}"
        self.shipped = path is None and self.path == shipped_oracle(track)
        if not self.path.is_file():
            raise BadData(f"no oracle results at {self.path}; run `rxr oracle --track {track}` first "
                          "(or pass oracle:FILE.json)")
        try:
            self.data = json.loads(self.path.read_text())
            self.table = self.data["behaviours"]
        except (json.JSONDecodeError, KeyError) as e:
            raise BadData(f"{self.path} is not an rxr oracle file ({e})") from None

    def params_for_behaviour(self, behaviour: str, ref: float | None = None) -> dict | None:
        """The oracle's parameters for a behaviour (None: not in the file); ``speed`` at ``ref`` (m/s).

        For speed each value is interpolated linearly between grid speeds (held beyond the ends), v_min and v_max
        as offsets from the speed; values at their default are dropped, v_min and v_max kept. Without ``ref``, the
        lowest grid speed is used.
        """
        if behaviour not in self.table:
            return None
        if behaviour != "speed":
            return dict(self.table[behaviour]["params"])
        grid = sorted(self.table["speed"]["grid"], key=lambda g: g["speed"])
        speeds = np.array([g["speed"] for g in grid])
        ref = float(ref if ref is not None else speeds[0])
        # interpolate offsets of the speed window and the other values
        rows = []
        for g in grid:
            p = dict(DEFAULTS) | g["params"]
            rows.append({**p, "v_min": p["v_min"] - g["speed"], "v_max": p["v_max"] - g["speed"]})
        out = {}
        for k in rows[0]:
            v = float(np.interp(ref, speeds, [r[k] for r in rows]))
            if k in ("v_min", "v_max"):
                v += ref
            out[k] = round(clamp(k, v), 4)
        return {k: v for k, v in out.items() if k in ("v_min", "v_max") or abs(v - DEFAULTS[k]) > 1e-9}

    def params_for(self, prompt: BehaviourPrompt) -> dict | None:
        return self.params_for_behaviour(prompt.behaviour, prompt.reference)


def oracle_cache(track: str) -> Path:
    """Where ``rxr oracle`` writes a track's results for this user."""
    return rxr_home() / "oracle" / f"{track}.json"


def shipped_oracle(track: str) -> Path:
    """The project's own oracle results for a shipped track (``datasets/oracle``)."""
    return DATASETS_DIR / "oracle" / f"{track}.json"


def find_oracle(track: str) -> Path:
    """The user's cache when present, else the shipped file (which may not exist either)."""
    cache = oracle_cache(track)
    return cache if cache.is_file() or not shipped_oracle(track).is_file() else shipped_oracle(track)
