"""Drive a file of answers: each answer's parameters rolled out on one track, and the wall contacts per instruction.

Wall hits count the answers whose drive touched a wall at least once (``--protocol paper``, the default: the
car halts and drives on; ``train``: the first contact ends the drive). The file is a chat set in the paper's answer format: ShareGPT JSON (upstream's GPT-4o distillation sets) or rxr's
JSONL. The instruction is read from the last user message (rxr's ``Human instruction: ...`` line or upstream's
``**Scenario**: ...`` line, else the whole message), the answer from the last assistant message through the
project's parser (upstream-only names dropped, ranges clamped). Where the instruction's words name a behaviour
(``env.behaviours.guess_behaviour``), the drive is also scored by that behaviour's metric against the default's.
"""

from __future__ import annotations

import re
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from robotxr1_cli.datagen.chat import read_chat
from robotxr1_cli.env.behaviours import METRIC_OF, BehaviourPrompt, default_reference, guess_behaviour
from robotxr1_cli.env.metrics import improvement, prompt_error
from robotxr1_cli.env.pool import rollout_many
from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.env.tracks import load_track
from robotxr1_cli.env.twin import TwinConfig, check_from_start, intent_of_instruction
from robotxr1_cli.errors import BadConfig, BadData
from robotxr1_cli.eval.control import distinct_jobs
from robotxr1_cli.llm.parsing import parse_mpc
from robotxr1_cli.params import param_key

_INSTRUCTION = (re.compile(r"Human instruction:\s*(.+)"), re.compile(r"\*\*Scenario\*\*:\s*(.+)"))


def instruction_of(user_text: str) -> str:
    """The instruction inside an MPC-role prompt (rxr's or upstream's), else the whole message, stripped."""
    for pattern in _INSTRUCTION:
        m = pattern.search(user_text)
        if m:
            return m.group(1).strip()
    return user_text.strip()


def read_answers(path: str | Path) -> list[tuple[str, str]]:
    """(instruction, answer text) of every conversation in a chat file; a clear error for anything else."""
    out = []
    for i, conv in enumerate(read_chat(path)):
        msgs = conv["messages"]
        users = [m["content"] for m in msgs if m["role"] == "user"]
        if not users:
            raise BadData(f"{path}: conversation {i} has no user message to read the instruction from")
        answers = [m["content"] for m in msgs if m["role"] == "assistant"]
        out.append((instruction_of(users[-1]), answers[-1] if answers else ""))
    return out


@dataclass(frozen=True)
class DrivenAnswer:
    """One answer driven: its parameters (None: nothing parseable), the drive, and its metric where one applies."""

    instruction: str
    params: dict | None
    parse_error: str | None
    crashed: bool | None  # touched a wall (training protocol: the crash that ended the drive)
    crash_time: float | None  # training protocol: simulated seconds into the rollout
    contacts: int | None  # wall contacts (paper protocol: the car halts and drives on)
    contact_s: float | None  # paper protocol: simulated seconds standing at a wall
    behaviour: str | None  # what the instruction's words ask for, when they say
    metric: str | None
    baseline: float | None  # the default parameters' error on that metric
    error: float | None
    improvement_pct: float | None
    twin_ok: bool | None = None  # --verify: the twin's verdict (None: not checked)
    twin_reason: str | None = None


def _behaviour(instruction: str) -> tuple[str | None, float | None]:
    try:
        return guess_behaviour(instruction)
    except BadConfig:
        return None, None


def drive_answers(path: str | Path, track: str = "grand_tour", workers: int | None = None, progress=None,
                  protocol: str = "paper", verify: bool = False, twin_min_speed: float | None = None) -> dict:
    """Drive every answer in ``path`` on ``track`` under ``protocol``; the answers and a summary per instruction.

    ``verify``: each answer is also checked on the digital twin from the protocol's start, one lap ahead, and
    ``wall_hits_with_twin`` counts the hits left when rejected answers keep the default parameters.
    """
    t0 = time.perf_counter()
    rows = read_answers(path)
    if not rows:
        raise BadData(f"{path} holds no answers")
    trk = load_track(track)
    parses = [parse_mpc(text) for _, text in rows]
    jobs, index = distinct_jobs([p.params for p in parses])
    results = rollout_many(RolloutConfig(track=track, protocol=protocol), jobs, workers, keep_trace=True,
                           progress=progress)
    base = results[0]
    driven = []
    for (instruction, _), p in zip(rows, parses):
        b, ref = _behaviour(instruction)
        if p.params is None:
            driven.append(DrivenAnswer(instruction, None, p.error, None, None, None, None, b, METRIC_OF.get(b or ""),
                                       None, None, None))
            continue
        res = results[index[param_key(p.params)]]
        scored: tuple[float | None, float | None, float | None] = (None, None, None)
        if b is not None:
            prompt = BehaviourPrompt(b, METRIC_OF[b], ref if ref is not None else default_reference(b), instruction)
            base_err, err = prompt_error(base, prompt, trk), prompt_error(res, prompt, trk)
            scored = (base_err, err, improvement(base_err, err))
        driven.append(DrivenAnswer(instruction, p.params, None, res.crashed, res.crash_time, res.contacts, res.contact_s,
                                   b, METRIC_OF[b] if b else None, *scored))
    out = {"file": str(path), "track": track, "protocol": protocol, "answers": len(driven),
           "unparsed": sum(d.params is None for d in driven), "wall_hits": sum(bool(d.crashed) for d in driven)}
    if verify:
        tcfg = TwinConfig() if twin_min_speed is None else TwinConfig(min_speed=twin_min_speed)
        driven = _verified(driven, RolloutConfig(track=track, protocol=protocol), workers, tcfg)
        out |= {"rejected": sum(d.twin_ok is False for d in driven),
                "wall_hits_with_twin": sum(_hit_with_twin(d, base.crashed) for d in driven)}
    return out | {"rollouts": len(jobs), "wall_seconds": round(time.perf_counter() - t0, 2),
                  "per_instruction": per_instruction(driven, base.crashed if verify else None),
                  "driven": [asdict(d) for d in driven]}


def _verified(driven: list[DrivenAnswer], rcfg: RolloutConfig, workers: int | None,
              tcfg: TwinConfig | None = None) -> list[DrivenAnswer]:
    verdicts = check_from_start(rcfg, [(d.params, intent_of_instruction(d.instruction)) for d in driven], workers,
                                cfg=tcfg)
    return [d if v is None else replace(d, twin_ok=v.ok, twin_reason=v.reason) for d, v in zip(driven, verdicts)]


def _hit_with_twin(d: DrivenAnswer, default_hits: bool | None) -> bool:
    """Whether the car touches a wall when a rejected answer keeps the defaults (and an unparsed one too)."""
    return bool(d.crashed) if d.twin_ok else bool(default_hits)


def per_instruction(driven: list[DrivenAnswer], default_hits: bool | None = None) -> list[dict]:
    """Answers, parsed answers, wall hits and mean improvement (where a metric applies) per instruction, most hits first.

    With ``default_hits`` (whether the default drive touched a wall; the answers were checked on the twin) each row
    also has ``rejected`` and ``wall_hits_with_twin``.
    """
    groups: dict[str, list[DrivenAnswer]] = {}
    for d in driven:
        groups.setdefault(d.instruction, []).append(d)
    out = []
    for instruction, ds in groups.items():
        imps = [d.improvement_pct for d in ds if d.improvement_pct is not None]
        row = {"instruction": instruction, "behaviour": ds[0].behaviour, "answers": len(ds),
               "parsed": sum(d.params is not None for d in ds), "wall_hits": sum(bool(d.crashed) for d in ds),
               "contacts": sum(d.contacts or 0 for d in ds),
               "mean_improvement_pct": sum(imps) / len(imps) if imps else None}
        if default_hits is not None:
            row |= {"rejected": sum(d.twin_ok is False for d in ds),
                    "wall_hits_with_twin": sum(_hit_with_twin(d, default_hits) for d in ds if d.params is not None)}
        out.append(row)
    return sorted(out, key=lambda r: (-r["wall_hits"], r["instruction"]))
