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
- ``replay:FILE.jsonl``: the answers a model gave, read back from an
  ``eval-control --completions`` file and parsed again (score them anew
  without the model, e.g. with ``--verify``).

Every other spec is a language model (``llm.backends.load_backend``),
adapted to a source by ``llm.roles.MPCTuner``.
"""

from __future__ import annotations

from robotxr1_cli.errors import BadConfig
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.roles import LLMOptions, MPCTuner
from robotxr1_cli.modelspec import FIXED_HELP, is_llm_spec, parse_spec
from robotxr1_cli.sources.base import ParamSource
from robotxr1_cli.sources.memories import MemoriesTeacher
from robotxr1_cli.sources.replay import ReplayAnswers
from robotxr1_cli.sources.tables import DefaultParams, OracleParams, ParamsFile, find_oracle, oracle_cache, shipped_oracle

__all__ = ["ParamSource", "DefaultParams", "ParamsFile", "OracleParams", "MemoriesTeacher", "ReplayAnswers", "is_llm_spec",
           "resolve_fixed", "resolve_source", "oracle_cache", "shipped_oracle", "find_oracle"]


def resolve_fixed(spec: str, track: str = "grand_tour") -> ParamSource:
    """The fixed parameter table a spec names (``modelspec`` kinds default, params, oracle, memories, replay)."""
    s = parse_spec(spec)
    if s.kind.name == "default":
        return DefaultParams()
    if s.kind.name == "params":
        return ParamsFile(s.arg)
    if s.kind.name == "oracle":
        return OracleParams(s.arg or None, track=track)
    if s.kind.name == "memories":
        return MemoriesTeacher(varied=s.arg == "varied")
    if s.kind.name == "replay":
        return ReplayAnswers(s.arg)
    raise BadConfig(f"--model '{spec}' is a language model, not a fixed table; use {FIXED_HELP}")


def resolve_source(spec: str, opts: LLMOptions | None = None, track: str = "grand_tour") -> ParamSource:
    """The parameter source for any ``--model`` spec; language models come wrapped in an MPCTuner."""
    if not is_llm_spec(spec):
        return resolve_fixed(spec, track)
    opts = opts or LLMOptions()
    return MPCTuner(load_backend(spec, opts), opts)
