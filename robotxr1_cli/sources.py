"""Parameter sources: what answers a behaviour prompt with MPC parameters, chosen by one ``--model`` spec.

A ``ParamSource`` takes a batch of behaviour prompts and returns one
parameter dict per prompt (``None`` marks an extraction failure). The fixed
sources answer from tables:

- ``default``: the car's default parameters (the baseline);
- ``params:FILE.json``: a hand-written parameter table per behaviour::

    {"centerline": {"qn": 0, "track_safety_margin": 0.9},
     "speed": {"v_min": "ref-0.1", "v_max": "ref"},
     "reverse": {"v_min": -2, "v_max": -1},
     "smooth": {"v_max": 2.0}}

  A value is a number or, for prompts with a reference (the requested
  speed), the string ``ref``, ``ref+X`` or ``ref-X``. Nothing in the file is
  evaluated as code; names and ranges are checked against the schema.
- ``oracle[:FILE.json]``: the best parameters ``rxr oracle`` found (the
  ceiling); without a file, the user's cache of the track, then the
  project's shipped results.
- ``memories``: what the retrieved memories' words suggest, nothing rolled
  out (the paper's kind of teacher: plausible, unoptimised);
  ``memories:varied`` draws each value from the range the words allow
  instead of taking its middle (one draw per instruction, reproducible).

Every other spec is a language model (``llm.backends.load_backend``),
adapted to a source by ``llm.roles.MPCTuner``.
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from robotxr1_cli.env.behaviours import BEHAVIOURS, BehaviourPrompt, guess_behaviour
from robotxr1_cli.errors import BadConfig, BadData, BadParams
from robotxr1_cli.files import read_config_file
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.rag import Retriever, load_retriever
from robotxr1_cli.llm.roles import LLMOptions, MPCTuner
from robotxr1_cli.modelspec import FIXED_HELP, is_llm_spec, parse_spec
from robotxr1_cli.params import BY_NAME, DEFAULTS, clamp, validate
from robotxr1_cli.paths import DATASETS_DIR, rxr_home

__all__ = ["ParamSource", "DefaultParams", "ParamsFile", "OracleParams", "MemoriesTeacher", "is_llm_spec",
           "resolve_fixed", "resolve_source", "oracle_cache", "shipped_oracle", "find_oracle"]


class ParamSource(Protocol):
    name: str

    def params_for_batch(self, prompts: Sequence[BehaviourPrompt]) -> list[dict | None]: ...


_REF = re.compile(r"^\s*ref\s*(?:([+-])\s*(\d+(?:\.\d+)?))?\s*$")


class _Fixed:
    """A source that answers each prompt alone, without a model call."""

    name = "fixed"

    def params_for(self, prompt: BehaviourPrompt) -> dict | None:
        raise NotImplementedError

    def params_for_batch(self, prompts: Sequence[BehaviourPrompt]) -> list[dict | None]:
        return [self.params_for(p) for p in prompts]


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


_EXAMPLE = re.compile(r"\b([a-z_]+) = (-?\d+(?:\.\d+)?)\b")  # "for example v_max = -1"
_TARGET = re.compile(r"\b(v_min|v_max) = target(?: - (\d+(?:\.\d+)?))?")  # "v_min = target - 0.1"
_MOVE = re.compile(r"\b(lower|raise|raising|narrow)\s+([a-z_]+)(?:[^.;]*?\(([^)]*)\))?", re.I)
_NUMS = re.compile(r"-?\d+(?:\.\d+)?")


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
                    out[name] = round(ref - (pick(off, 5 * off) if rng and off else off), 2)
            for verb, name, example in _MOVE.findall(low):
                if name not in BY_NAME or name in out:
                    continue
                nums = [float(x) for x in _NUMS.findall(example or "")]
                d = DEFAULTS[name]
                if verb.lower() == "narrow" and nums:
                    out[name] = pick(nums[0] * 0.5, nums[0] * 1.5) if rng else nums[0]
                elif verb.lower() == "lower":
                    if len(nums) >= 2:
                        out[name] = pick(nums[0], nums[1])
                    elif nums:  # "towards 0"
                        out[name] = pick(nums[0], nums[0] + 0.3 * (d - nums[0])) if rng else nums[0]
                    else:
                        out[name] = pick(d * 0.1, d * 0.5) if rng else d * 0.3
                elif nums:  # "raise X (up to N)" or "(A to B)"
                    out[name] = pick(min(nums) if len(nums) > 1 else max(d, max(nums) / 4), max(nums)) if rng else max(nums)
                else:
                    out[name] = pick(d * 2, d * 4) if rng and d else (d * 3 if d else 1.0)
            for name, value in _EXAMPLE.findall(low):
                if name in BY_NAME and name not in out:
                    v = float(value)
                    out[name] = pick(v * 0.5, v * 1.5) if rng else v
        if ref is not None:  # a requested speed bounds the speed, whatever else the memories said
            out["v_max"] = ref
            out["v_min"] = out.get("v_min", ref - 0.1) if rng else ref - 0.1
        out = {k: clamp(k, v) for k, v in out.items()}
        if out.get("v_min", DEFAULTS["v_min"]) > out.get("v_max", DEFAULTS["v_max"]):
            out["v_min"] = out.get("v_max", DEFAULTS["v_max"])
        return out

    def params_for(self, prompt: BehaviourPrompt) -> dict:
        return self.params_for_text(prompt.prompt, prompt.reference if prompt.behaviour == "speed" else None)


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


def resolve_fixed(spec: str, track: str = "grand_tour") -> ParamSource:
    """The fixed parameter table a spec names (``modelspec`` kinds default, params, oracle, memories)."""
    s = parse_spec(spec)
    if s.kind.name == "default":
        return DefaultParams()
    if s.kind.name == "params":
        return ParamsFile(s.arg)
    if s.kind.name == "oracle":
        return OracleParams(s.arg or None, track=track)
    if s.kind.name == "memories":
        return MemoriesTeacher(varied=s.arg == "varied")
    raise BadConfig(f"--model '{spec}' is a language model, not a fixed table; use {FIXED_HELP}")


def resolve_source(spec: str, opts: LLMOptions | None = None, track: str = "grand_tour") -> ParamSource:
    """The parameter source for any ``--model`` spec; language models come wrapped in an MPCTuner."""
    if not is_llm_spec(spec):
        return resolve_fixed(spec, track)
    opts = opts or LLMOptions()
    return MPCTuner(load_backend(spec, opts), opts)
