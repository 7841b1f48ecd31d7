"""What answers an instruction in deploy-chat: a language model in the MPC role, or a fixed parameter table.

Both give an ``Answer`` (parameters over the defaults, what the parser changed, latency, tokens), so the session
treats a model and a table alike. ``answerer_for`` picks the one a ``--model`` spec's source needs.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

from robotxr1_cli.env.behaviours import BehaviourPrompt, default_reference, guess_behaviour
from robotxr1_cli.errors import BadConfig
from robotxr1_cli.llm.roles import MPCTuner
from robotxr1_cli.sources import DefaultParams, OracleParams, ParamsFile

_NORMAL = re.compile(r"\b(normal|default|as before|usual|regular)\b", re.I)
_SMOOTH = re.compile(r"smooth|jerk|fluid|gentl|comfort", re.I)


@dataclass
class Answer:
    """One answer to an instruction: parameters over the defaults, the changes or notes, latency (s) and tokens."""

    params: dict | None  # None: nothing usable came back
    changes: list[str] = field(default_factory=list)
    completion: str = ""
    latency_s: float = 0.0
    tokens: int = 0
    error: str | None = None
    kind: str = "model"  # "model": changes are parser repairs; "table": notes on how the words were read

    @property
    def tok_s(self) -> float | None:
        return self.tokens / self.latency_s if self.tokens and self.latency_s > 0 else None


class ModelAnswerer:
    """A language model in the MPC role (any backend)."""

    def __init__(self, tuner: MPCTuner):
        self.tuner, self.name = tuner, tuner.name

    def answer(self, instruction: str) -> Answer:
        t = time.perf_counter()
        rec = self.tuner.ask(instruction)
        return Answer(rec["params"], rec["changes"], rec["completion"], time.perf_counter() - t,
                      rec["completion_tokens"], rec["error"])


class TableAnswerer:
    """``default``, ``params:FILE`` or ``oracle``: the instruction's behaviour read from its words.

    "normal", "default" or "as before" ask for the defaults; a request with a speed gets that speed
    whatever else it asks (the oracle: its smooth parameters with the speed bounds at that speed when
    it also asks for smoothness).
    """

    def __init__(self, source):
        self.source = source
        self.name = f"oracle ({source.path.name})" if isinstance(source, OracleParams) else source.name

    def answer(self, instruction: str) -> Answer:
        t = time.perf_counter()
        if isinstance(self.source, DefaultParams) or _NORMAL.search(instruction):
            return Answer({}, ["the default parameters"], "", time.perf_counter() - t, kind="table")
        try:
            behaviour, ref = guess_behaviour(instruction)
        except BadConfig as e:
            return Answer(None, error=str(e).split(";")[0], latency_s=time.perf_counter() - t, kind="table")
        ref = default_reference(behaviour, ref)
        params = self._params(behaviour, ref)
        if params is not None and behaviour == "speed" and _SMOOTH.search(instruction):
            bounds = {k: v for k, v in params.items() if k in ("v_min", "v_max")}
            params = (self._params("smooth", 0.0) or {}) | bounds
        if params is None:
            return Answer(None, error=f"{self.name} has no answer for '{behaviour}'", latency_s=time.perf_counter() - t,
                          kind="table")
        return Answer(params, [f"read as '{behaviour}'" + (f" at {ref:g} m/s" if behaviour == "speed" else "")],
                      "", time.perf_counter() - t, kind="table")

    def _params(self, behaviour: str, ref: float) -> dict | None:
        if isinstance(self.source, OracleParams):
            return self.source.params_for_behaviour(behaviour, ref)
        return self.source.params_for(BehaviourPrompt(behaviour, "", ref, ""))


def answerer_for(source):
    """The chat answerer for a parameter source (``sources.resolve_source``)."""
    if isinstance(source, MPCTuner):
        return ModelAnswerer(source)
    if isinstance(source, (DefaultParams, ParamsFile, OracleParams)):
        return TableAnswerer(source)
    raise BadConfig(f"deploy-chat cannot ask {type(source).__name__}")
