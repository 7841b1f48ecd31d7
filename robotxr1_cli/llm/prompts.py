"""The two prompts of the paper, built from the parameter schema and retrieved memories.

MPC role: the model reads a driving instruction and answers with new MPC
weights and constraints. Decision role: the model reads a window of robot
states and says whether the car follows an instruction. Both are returned as
chat messages (system + user); each backend applies its own chat template.
"""

from __future__ import annotations

from typing import Sequence

from robotxr1_cli.params import SCHEMA

MPC_SYSTEM = (
    "You tune the model predictive controller (MPC) of an autonomous 1:10 scale race car. "
    "You read a human instruction and answer with new MPC parameters that make the car behave as asked."
)

COST = (
    "The MPC tracks a racing line in Frenet coordinates (s along the line, n lateral offset, alpha heading error). "
    "Each stage costs qv*(v - v_ref)^2 + qn*n^2 + qalpha*alpha^2 + qac*a^2 + qddelta*ddelta^2, where v_ref is "
    "the racing line's speed profile clipped into [v_min, v_max], subject to v_min <= v <= v_max, "
    "a_min <= a <= a_max, |lateral acceleration| <= alat_max and the track boundaries shrunk by "
    "track_safety_margin on both sides."
)

MPC_SHAPE = (
    "Think step by step inside <reasoning>...</reasoning>, naming the goal and the memories you use. Then give "
    "<answer>new_mpc_params = {'name': value, ...}</answer> with only the parameters you change; the others keep "
    "their defaults. Use the exact names from the table and numbers inside the ranges."
)

DECISION_SYSTEM = (
    "You watch the state of an autonomous 1:10 scale race car and judge whether its driving follows a human instruction."
)

DECISION_SHAPE = (
    "Answer in this format: <reasoning>your step-by-step analysis of the numbers</reasoning> "
    "<explanation>a short explanation</explanation> <answer>Adhering to Human: True</answer> or "
    "<answer>Adhering to Human: False</answer>."
)

STATE_FIELDS = ("s", "d", "s_speed", "d_speed", "d_left", "d_right")


def _num(x: float) -> str:
    return f"{x:g}"


def param_table() -> str:
    """The parameter schema as a Markdown table: name, range, default and meaning."""
    rows = ["| name | min | max | default | meaning |", "|---|---|---|---|---|"]
    rows += [f"| {p.name} | {_num(p.low)} | {_num(p.high)} | {_num(p.default)} | {p.meaning} |" for p in SCHEMA]
    return "\n".join(rows)


def mpc_messages(instruction: str, memories: Sequence[str] = ()) -> list[dict]:
    """The MPC-role chat (system + user): the cost, parameter table, memories, answer format and instruction."""
    parts = [COST, "Parameters:\n" + param_table()]
    if memories:
        parts.append("Memories:\n" + "\n".join(f"- {m}" for m in memories))
    parts.append(MPC_SHAPE)
    parts.append(f"Human instruction: {instruction}")
    return [{"role": "system", "content": MPC_SYSTEM}, {"role": "user", "content": "\n\n".join(parts)}]


def format_window(window: dict) -> str:
    """A state window (dict of per-sample lists plus flags) as a compact table."""
    samples = window["samples"]
    lines = ["| t | " + " | ".join(STATE_FIELDS) + " |", "|" + "---|" * (len(STATE_FIELDS) + 1)]
    for i, row in enumerate(samples):
        lines.append(f"| {i / window.get('rate_hz', 10):.1f} | " + " | ".join(f"{row[k]:.2f}" for k in STATE_FIELDS) + " |")
    flags = f"reversing: {bool(window.get('reversing', False))}, crashed: {bool(window.get('crashed', False))}"
    dur = len(samples) / window.get("rate_hz", 10)
    return (f"State history ({len(samples)} samples over {dur:.1f} s; s, d, d_left, d_right in m; speeds in m/s):\n"
            + "\n".join(lines) + f"\nFlags: {flags}")


def decision_messages(instruction: str, window: dict, hints: Sequence[str] = ()) -> list[dict]:
    """The decision-role chat (system + user): the state window, hints, answer format and instruction."""
    parts = [format_window(window)]
    if hints:
        parts.append("Hints:\n" + "\n".join(f"- {h}" for h in hints))
    parts.append(DECISION_SHAPE)
    parts.append(f"Human instruction: {instruction}\nDoes the car follow this instruction?")
    return [{"role": "system", "content": DECISION_SYSTEM}, {"role": "user", "content": "\n\n".join(parts)}]
