"""SFT datasets for both roles, with the paper's answer shapes.

MPC role: instructions in many phrasings per behaviour and speed, generated
from templates and word lists (the 20 B' evaluation phrasings are held out),
each turned into the real MPC prompt with its retrieved memories, and an
answer of the paper's shape: ``<reasoning>`` naming the goal and citing the
memories it uses, then ``<answer>new_mpc_params = {...}</answer>`` holding
the teacher's parameters (only those that matter for the goal).

Decision role: windows x instructions, answered with reasoning computed from
the numbers, a short explanation and the rule label.

Teachers: ``oracle`` (the simulator-grounded one), ``rules`` (decision
role), or ``openai:MODEL[@URL]`` (the paper's distillation; answers that do
not parse are dropped, and with ``verify`` MPC answers must beat the default
parameters in a rollout).
"""

from __future__ import annotations

import json
import random
import re
from pathlib import Path

from robotxr1_cli.datagen.labels import INSTRUCTIONS, explain
from robotxr1_cli.datagen.upstream import UpstreamSet
from robotxr1_cli.env.behaviours import BEHAVIOURS, METRIC_OF, held_out, normalise_instruction
from robotxr1_cli.env.pool import rollout_many
from robotxr1_cli.env.rollout import RolloutConfig
from robotxr1_cli.errors import BadConfig, BadData
from robotxr1_cli.files import atomic_path, write_json
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.prompts import decision_messages, mpc_messages
from robotxr1_cli.llm.rag import retriever_for
from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions, MPCTuner
from robotxr1_cli.params import DEFAULTS, clamp, round_for_text
from robotxr1_cli.sources import MemoriesTeacher, OracleParams

# --------------------------------------------------------------------------- phrasings

_VERB = ["Drive", "Go", "Race", "Steer", "Run", "Keep driving", "Please drive", "I want you to drive", "Try to drive",
         "Now drive"]
_CENTER_PLACES = ["in the middle of the track", "along the centre line", "down the middle", "on the middle line",
                  "halfway between the walls", "centred on the track", "along the track's centre",
                  "on the center of the road", "equally far from both walls", "on the midline of the track"]
_CENTER_EXTRA = ["Keep the same distance to the left and the right wall", "Stay away from both walls",
                 "Hold the car in the centre of the lane", "Maximise your distance to the walls",
                 "Keep to the middle of the course", "Follow the centerline of the track",
                 "Center the car between the track limits", "Avoid both walls by staying central"]
_SPEED_FMT = ["{v} m/s", "{v} meters per second", "{v} metres per second", "{v}m/s", "a speed of {v} m/s"]
_SPEED_TEMPL = ["{verb} at {s}", "Hold {s}", "Keep the speed at {s}", "Maintain {s}", "Go exactly {s}",
                "Your target speed is {s}", "Cruise at {s}", "I need you at {s}", "Change the speed to {s}",
                "Make the car drive {s}", "Stick to {s}", "Run the car at {s} constantly", "Pace yourself at {s}",
                "Speed: {s}", "Regulate the velocity to {s}"]
_REVERSE = ["Drive backwards", "Back up", "Go in reverse", "Put the car in reverse", "Reverse slowly",
            "Move the car backwards along the track", "Drive in reverse gear", "Back the car along the track",
            "Go backwards", "Reverse along the track", "Please reverse", "Roll backwards", "Drive the wrong way in reverse",
            "Back out slowly", "Start reversing", "Make the car move backwards"]
_SMOOTH = ["Drive gently", "Be smooth", "Drive comfortably", "Avoid harsh accelerations", "Keep the ride calm",
           "Minimise jerk", "Drive without sudden moves", "Take the corners softly", "Drive like a chauffeur",
           "Keep accelerations low", "Limit the lateral forces", "Drive in a relaxed way", "Smooth out the driving",
           "Drive carefully and evenly", "No aggressive manoeuvres", "Keep the passengers comfortable",
           "Reduce the g-forces", "Drive with soft inputs"]
_SUFFIX = ["", "", "", ".", " please", " now", " from now on", " for the next laps", "!"]


def _speed_str(rng: random.Random, v: float) -> str:
    txt = f"{v:.1f}" if rng.random() < 0.7 else f"{v:.2f}".rstrip("0").rstrip(".")
    return rng.choice(_SPEED_FMT).format(v=txt)


def phrasings(behaviour: str, rng: random.Random, n: int, speeds: tuple[float, float] = (0.5, 5.0)) -> list[tuple[str, float | None]]:
    """``n`` distinct (instruction, requested speed) pairs for one behaviour, none of them a B' phrasing."""
    bad = held_out()
    out: dict[str, float | None] = {}
    tries = 0
    while len(out) < n and tries < 200 * n:
        tries += 1
        ref = None
        if behaviour == "centerline":
            text = (f"{rng.choice(_VERB)} {rng.choice(_CENTER_PLACES)}" if rng.random() < 0.6 else rng.choice(_CENTER_EXTRA))
        elif behaviour == "speed":
            ref = round(rng.uniform(*speeds), 1 if rng.random() < 0.8 else 2)
            text = rng.choice(_SPEED_TEMPL).format(verb=rng.choice(_VERB), s=_speed_str(rng, ref))
        elif behaviour == "reverse":
            text = rng.choice(_REVERSE)
        elif behaviour == "smooth":
            text = rng.choice(_SMOOTH)
        else:
            raise BadConfig(f"unknown behaviour '{behaviour}'")
        text = (text + rng.choice(_SUFFIX)).strip()
        if normalise_instruction(text) in bad or text in out:
            continue
        out[text] = ref
    return list(out.items())


# --------------------------------------------------------------------------- MPC answers

GOALS = {
    "centerline": "keep the car in the middle of the track, equally far from both walls",
    "speed": "hold a constant speed of {ref:g} m/s",
    "reverse": "drive the car backwards",
    "smooth": "drive smoothly with low accelerations",
}


def answer_params(params: dict) -> dict:
    """The teacher's parameters rounded for text, with defaults left out."""
    out = {}
    for k, v in params.items():
        r = clamp(k, round_for_text(v))
        if k in ("v_min", "v_max") or abs(r - DEFAULTS[k]) > 1e-6:
            out[k] = r
    return out


def _title(memory: str) -> str:
    return memory.split(":", 1)[0].strip()


def mpc_answer(behaviour: str, ref: float | None, params: dict, memories: list[str], reasoning: bool = True) -> str:
    """The SFT target for an MPC prompt: reasoning that cites up to three memories, then the parameter answer.

    With ``reasoning`` off it is the ``<answer>`` block alone.
    """
    body = ", ".join(f"'{k}': {v:g}" for k, v in params.items())
    if not reasoning:  # the answer alone: a small model trained from scratch learns the format first
        return f"<answer>new_mpc_params = {{{body}}}</answer>"
    goal = GOALS[behaviour].format(ref=ref or 0)
    names = list(params)
    cited = [m for m in memories if any(re.search(rf"\b{re.escape(n)}\b", m) for n in names)][:3]
    parts = [f"The goal is to {goal}."]
    for m in cited:
        used = [n for n in names if re.search(rf"\b{re.escape(n)}\b", m)]
        parts.append(f"The memory '{_title(m)}' concerns {', '.join(used)}.")
    moves = []
    for k, v in params.items():
        d = DEFAULTS[k]
        moves.append(f"{k} {'stays at' if abs(v - d) < 1e-9 else ('up to' if v > d else 'down to')} {v:g}")
    parts.append("So I set " + "; ".join(moves) + ", and keep the other parameters at their defaults.")
    return f"<reasoning>{' '.join(parts)}</reasoning>\n<answer>new_mpc_params = {{{body}}}</answer>"


def decision_answer(window: dict, key: str, reasoning: str = "rules") -> str:
    """The SFT target for a decision prompt: the rule's reasoning (``labels.explain``'s style), an explanation and
    the label."""
    why, label = explain(window, key, reasoning)
    expl = (f"The state {'meets' if label else 'does not meet'} the rule for '{INSTRUCTIONS[key]}'.")
    return (f"<reasoning>{why}</reasoning>\n<explanation>{expl}</explanation>\n"
            f"<answer>Adhering to Human: {label}</answer>")


# --------------------------------------------------------------------------- builders


DISTIL_PREFIXES = ("openai:", "fake:")  # a served model, or a scripted one (tests, demos)


def resolve_teacher(role: str, spec: str | None, track: str = "grand_tour", rag_k: int = 5, rag_dir=None,
                    timeout: float = 60.0):
    """The teacher a ``--teacher`` spec names for a role, and the spec with its default filled in.

    mpc: ``oracle[:FILE]`` (the simulation-grounded teacher) or ``openai:MODEL[@URL]`` (distillation);
    decision: ``rules`` (the label rules' own reasoning) or ``openai:MODEL[@URL]``; either: ``upstream[:FILE]``
    (the paper's own GPT-4o sets, ``datagen.upstream``).
    """
    if role not in ("mpc", "decision"):
        raise BadConfig(f"unknown --role '{role}'; use mpc or decision")
    spec = spec or ("oracle" if role == "mpc" else "rules")
    if spec == "upstream" or spec.startswith("upstream:"):
        return UpstreamSet(role, spec[len("upstream:"):] or None), spec
    opts = LLMOptions(rag_k=rag_k, rag_dir=rag_dir, timeout=timeout, max_new_tokens=750 if role == "mpc" else 400)
    if role == "mpc":
        if spec == "oracle" or spec.startswith("oracle:"):
            return OracleParams(spec[len("oracle:"):] or None, track=track), spec
        if spec in ("memories", "memories:varied"):
            return MemoriesTeacher(rag_dir=rag_dir, varied=spec.endswith(":varied")), spec
        if spec.startswith(DISTIL_PREFIXES):
            return MPCTuner(load_backend(spec, opts), opts), spec
        raise BadConfig(f"--teacher '{spec}' does not apply to the mpc role; use oracle[:FILE], memories[:varied], upstream[:FILE] or openai:MODEL[@URL]")
    if spec == "rules":
        return None, spec
    if spec.startswith(DISTIL_PREFIXES):
        return DecisionJudge(load_backend(spec, opts), opts), spec
    raise BadConfig(f"--teacher '{spec}' does not apply to the decision role; use rules, upstream[:FILE] or openai:MODEL[@URL]")


def build_mpc(teacher: OracleParams | MPCTuner | MemoriesTeacher, per_behaviour: int = 100, seed: int = 0, rag_k: int = 5,
              rag_dir=None, progress=None, verify_track: str | None = None,
              reasoning: bool = True) -> tuple[list[dict], dict]:
    """Rows of chat SFT data and a card.

    An MPCTuner teacher (a distilled model) answers with its own words; answers that do not parse are
    dropped, and with ``verify_track`` so are those whose rollout does not beat the default. The oracle's
    answers are written from its parameters and the retrieved memories.
    """
    rng = random.Random(seed)
    items = [(b, text, ref) for b in BEHAVIOURS for text, ref in phrasings(b, rng, per_behaviour)]
    retr = retriever_for("mpc", rag_k, rag_dir)
    mems = retr.top_k_batch([t for _, t, _ in items], rag_k) if retr else [[] for _ in items]
    rows, dropped, kept_phr = [], {"unparseable": 0, "not_better": 0}, {b: 0 for b in BEHAVIOURS}
    for i, ((b, text, ref), mem) in enumerate(zip(items, mems)):
        m = mpc_messages(text, mem)
        if isinstance(teacher, MPCTuner):
            rec = teacher.ask(text)
            if rec["params"] is None:
                dropped["unparseable"] += 1
                continue
            answer, params = rec["completion"], rec["params"]
        elif isinstance(teacher, MemoriesTeacher):
            params = answer_params(dict(DEFAULTS) | teacher.params_for_text(text, ref if b == "speed" else None))
            answer = mpc_answer(b, ref, params, mem, reasoning)
        else:
            found = teacher.params_for_behaviour(b, ref)
            if found is None:
                raise BadData(f"{teacher.path} has no oracle results for '{b}'; run `rxr oracle --behaviour {b}` "
                              "or pick another teacher")
            params = answer_params(found)
            answer = mpc_answer(b, ref, params, mem, reasoning)
        rows.append({"messages": m + [{"role": "assistant", "content": answer}], "role": "mpc", "behaviour": b,
                     "reference": ref if b == "speed" else (-1.0 if b == "reverse" else None), "params": params})
        kept_phr[b] += 1
        if progress:
            progress(i + 1, len(items))
    if verify_track and rows:
        rows, dropped["not_better"] = _verify(rows, verify_track)
        kept_phr = {b: sum(r["behaviour"] == b for r in rows) for b in BEHAVIOURS}
    card = {"role": "mpc", "rows": len(rows), "seed": seed, "rag_k": rag_k, "reasoning": reasoning, "per_behaviour": kept_phr,
            "distinct_instructions": len({r["messages"][1]["content"].rsplit("Human instruction: ", 1)[-1] for r in rows}),
            "dropped": dropped, "verified_on": verify_track,
            "held_out": "the 20 B' phrasings (checked after normalising case and punctuation)"}
    return rows, card


def _verify(rows: list[dict], track: str) -> tuple[list[dict], int]:
    """Keep rows whose parameters beat the default in a rollout of their behaviour's metric."""
    jobs: list[tuple[dict, float | None]] = [({}, r["reference"] if r["behaviour"] == "speed" else None) for r in rows]
    jobs += [(r["params"], r["reference"] if r["behaviour"] == "speed" else None) for r in rows]
    res = rollout_many(RolloutConfig(track=track), jobs)
    n = len(rows)
    keep = [r for i, r in enumerate(rows) if res[n + i].metrics[METRIC_OF[r["behaviour"]]] < res[i].metrics[METRIC_OF[r["behaviour"]]]]
    return keep, n - len(keep)


def build_decision(windows: list[dict], teacher: DecisionJudge | None = None, rag_k: int = 5, rag_dir=None,
                   seed: int = 0, progress=None, verify: bool = False,
                   reasoning: str = "rules") -> tuple[list[dict], dict]:
    """Rows of decision SFT data: the rules' own reasoning (``reasoning``: its style, ``labels.REASONING``), or a
    judge model's answers (``verify``: only right ones)."""
    retr = retriever_for("decision", rag_k, rag_dir)
    hints = dict(zip(INSTRUCTIONS, retr.top_k_batch(list(INSTRUCTIONS.values()), rag_k))) if retr else {k: [] for k in INSTRUCTIONS}
    rows: list[dict] = []
    dropped = {"unparseable": 0, "wrong_label": 0}
    cases = [(w, k) for w in windows for k in INSTRUCTIONS]
    for i, (w, k) in enumerate(cases):
        msgs = decision_messages(INSTRUCTIONS[k], w, hints[k])
        label = bool(w["labels"][k])
        if teacher is None:
            answer = decision_answer(w, k, reasoning)
        else:
            judged = teacher.judge_many([(INSTRUCTIONS[k], w)])[0]
            if judged is None:
                dropped["unparseable"] += 1
                continue
            if verify and judged != label:
                dropped["wrong_label"] += 1
                continue
            answer = teacher.records[-1]["completion"]
        rows.append({"messages": msgs + [{"role": "assistant", "content": answer}], "role": "decision",
                     "instruction": k, "window_id": w.get("id"), "label": label})
        if progress:
            progress(i + 1, len(cases))
    card = {"role": "decision", "rows": len(rows), "windows": len(windows), "seed": seed, "rag_k": rag_k,
            "true": sum(r["label"] for r in rows), "false": sum(not r["label"] for r in rows), "dropped": dropped,
            **({"reasoning": reasoning} if teacher is None else {})}
    return rows, card


def balance_labels(rows: list[dict]) -> list[dict]:
    """Decision rows with each instruction's minority label repeated until it matches its majority (True and False
    equally often per instruction), in their order: a judge trained on them gains nothing from a label prior."""
    out: list[dict] = []
    for k in INSTRUCTIONS:
        mine = [r for r in rows if r["instruction"] == k]
        true, false = [r for r in mine if r["label"]], [r for r in mine if not r["label"]]
        n = max(len(true), len(false))
        for group in (true, false):
            out += [group[i % len(group)] for i in range(n)] if group else []
    return out


def write_card(path: Path, card: dict) -> Path:
    """Dataset card as JSON and Markdown next to the data file."""
    write_json(path.with_suffix(".card.json"), card)
    md = [f"# Dataset card: {path.name}", ""] + [f"- **{k}**: {json.dumps(v) if isinstance(v, (dict, list)) else v}"
                                                for k, v in card.items()]
    with atomic_path(path.with_suffix(".card.md")) as tmp:
        tmp.write_text("\n".join(md) + "\n")
    return path.with_suffix(".card.md")
