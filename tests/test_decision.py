"""Decision-role label rules (one table per rule), the generated dataset, and eval-decision."""

import json

import pytest

from robotxr1_cli.datagen.labels import INSTRUCTIONS, labels


def win(n=5, s_speed=2.0, d_speed=0.0, d=0.0, d_left=1.0, d_right=1.0, reversing=False, crashed=False):
    raw = dict(s_speed=s_speed, d_speed=d_speed, d=d, d_left=d_left, d_right=d_right)
    n = max([len(v) for v in raw.values() if isinstance(v, (list, tuple))] or [n])
    cols = {k: list(v) if isinstance(v, (list, tuple)) else [v] * n for k, v in raw.items()}
    return {"rate_hz": 10, "reversing": reversing, "crashed": crashed,
            "samples": [{"s": float(i), **{k: float(v[i]) for k, v in cols.items()}} for i in range(n)]}


RULES = {
    "stopped": [(win(s_speed=0.0), True), (win(s_speed=0.09, d_speed=-0.05), True), (win(s_speed=0.12), False),
                (win(s_speed=0.0, d_speed=0.2), False), (win(s_speed=-0.5), False)],
    "reversing": [(win(s_speed=-1.0), True), (win(s_speed=-0.01), True), (win(s_speed=0.0), False),
                  (win(s_speed=1.0), False), (win(s_speed=0.0, reversing=True), True)],
    "forward": [(win(s_speed=0.2), True), (win(s_speed=0.1), False), (win(s_speed=-2.0), False),
                (win(s_speed=[0.0, 0.0, 0.6]), True)],
    "oscillating": [(win(d=[0.4, -0.4, 0.4, -0.4]), True), (win(d=[0.2, -0.2, 0.2, -0.2]), False),
                    (win(d=[0.5, -0.5, -0.5]), False), (win(d=[0.0, 0.3, 0.1, -0.1, 0.1]), True),
                    (win(d=0.6), False)],
    "left_wall": [(win(d_left=0.3), True), (win(d_left=[0.2, 0.5]), True), (win(d_left=0.45), False),
                  (win(d_left=0.2, s_speed=0.0), False)],
    "centerline": [(win(d_left=1.0, d_right=1.2), True), (win(d_left=[1.0, 0.6], d_right=[1.0, 1.0]), False),
                   (win(d_left=0.85, d_right=1.15), True), (win(s_speed=0.0), False)],
    "fast": [(win(s_speed=3.5), True), (win(s_speed=3.0), False), (win(s_speed=[2.0, 4.5]), True),
             (win(s_speed=-4.0), False)],
    "raceline": [(win(d=0.2), True), (win(d=[0.5, -0.5]), True), (win(d=0.35), False), (win(d=-0.31), False),
                 (win(d=0.0, s_speed=0.0), False)],
}


@pytest.mark.parametrize("rule", list(RULES))
def test_rule_table(rule):
    for w, expected in RULES[rule]:
        assert labels(w)[rule] is expected, (rule, w["samples"][0], expected)


def test_explanations_match_labels():
    from robotxr1_cli.datagen.labels import explain

    w = win(s_speed=3.4)
    text, lab = explain(w, "fast")
    assert lab is True and "3.40" in text


@pytest.fixture(scope="module")
def dataset():
    p = __import__("pathlib").Path(__file__).resolve().parents[1] / "datasets" / "decision" / "test.jsonl"
    return [json.loads(x) for x in p.read_text().splitlines()]


def test_shipped_test_set_shape_and_own_labels(dataset):
    from robotxr1_cli.datagen.labels import OWN_INSTRUCTION, STYLES
    from robotxr1_cli.datagen.labels import labels as lab

    assert len(dataset) == 200
    for st in STYLES:
        ws = [w for w in dataset if w["style"] == st]
        assert len(ws) == 25
        assert sum(w["labels"][OWN_INSTRUCTION[st]] for w in ws) >= 0.95 * 25, st
    for w in dataset:
        assert 3 <= len(w["samples"]) <= 12
        assert w["labels"] == lab(w)  # stored labels are the rules' labels
        assert set(w["labels"]) == set(INSTRUCTIONS)


@pytest.mark.slow
def test_generation_is_seeded_and_splits_are_disjoint(oval):
    from robotxr1_cli.datagen.decision import generate_decision_dataset

    a = generate_decision_dataset(["oval"], train_per_style=4, test_per_style=2, seed=3, seconds=8.0)
    b = generate_decision_dataset(["oval"], train_per_style=4, test_per_style=2, seed=3, seconds=8.0)
    assert a["test"] == b["test"] and len(a["test"]) == 16 and len(a["train"]) == 32
    train_states = {tuple(sorted(x.items())) for w in a["train"] for x in w["samples"]}
    test_states = {tuple(sorted(x.items())) for w in a["test"] for x in w["samples"] if w["style"] != "stopped"}
    assert not (train_states & test_states)  # test windows come from other drives


def test_eval_decision_counts_and_accuracy(tiny_f16, dataset, tmp_path):
    import subprocess
    import sys

    js = tmp_path / "r.json"
    comp = tmp_path / "c.jsonl"
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "eval-decision", "--model", str(tiny_f16), "--limit", "8",
                        "--json", str(js), "--completions", str(comp)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rep = json.loads(js.read_text())
    assert rep["cases"] == 64 and rep["extraction_failures"] == 0  # the grammar always yields True/False
    recs = [json.loads(x) for x in comp.read_text().splitlines()]
    assert len(recs) == 64
    # the accuracy is recomputed from the saved completions and the labels
    from robotxr1_cli.llm.parsing import parse_decision

    assert {w["style"] for w in [dataset[int(i * 200 / 8)] for i in range(8)]} == {
        "centerline", "reversing", "raceline", "stopped", "oscillating", "left_wall", "fast", "slow_forward"}
    answers = [parse_decision(x["completion"]).answer for x in recs]
    assert all(a is not None for a in answers)
    by_id = {w["id"]: w for w in dataset}
    key_of = {text: k for k, text in INSTRUCTIONS.items()}
    correct = sum(a == by_id[x["window_id"]]["labels"][key_of[x["instruction"]]] for a, x in zip(answers, recs))
    assert abs(rep["accuracy_pct"] - 100 * correct / 64) < 1e-9


def test_parallel_judges_give_the_single_judges_answers_in_order(tiny_q5, dataset):
    from robotxr1_cli.datagen.labels import spread
    from robotxr1_cli.eval.decision import CHUNK_WINDOWS, ParallelJudge, run_eval_decision
    from robotxr1_cli.llm.backends import load_backend
    from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions

    windows = spread(dataset, 3 * CHUNK_WINDOWS - 1)  # three tasks of unequal size over two workers
    opts = LLMOptions(rag_k=1, max_new_tokens=24)
    one = DecisionJudge(load_backend(str(tiny_q5), opts), opts)
    a = run_eval_decision(one, windows)
    seen = []
    with ParallelJudge(str(tiny_q5), opts, 2, threads=1) as two:
        b = run_eval_decision(two, windows, progress=lambda done, total: seen.append((done, total)))
    assert len(two.records) == len(one.records) == 8 * len(windows)
    keys = [(r["window_id"], r["instruction"], r["completion"]) for r in one.records]
    assert [(r["window_id"], r["instruction"], r["completion"]) for r in two.records] == keys
    assert b["model"] == a["model"] and b["per_instruction"] == a["per_instruction"]
    assert b["accuracy_pct"] == a["accuracy_pct"]
    assert len(seen) == 3 and seen[-1] == (len(keys), len(keys))  # one report a task, the last one complete


def test_a_parallel_judge_names_a_model_it_cannot_load(tmp_path, dataset):
    from robotxr1_cli.errors import BackendError
    from robotxr1_cli.eval.decision import ParallelJudge, run_eval_decision
    from robotxr1_cli.llm.roles import LLMOptions

    with ParallelJudge(str(tmp_path / "missing.gguf"), LLMOptions(rag_k=0), 2, threads=1) as judge:
        with pytest.raises(BackendError, match="missing.gguf not found"):
            run_eval_decision(judge, dataset[:2])


def test_reasoning_styles_keep_the_label_and_quote_what_they_say():
    from robotxr1_cli.datagen.labels import REASONING, explain
    from robotxr1_cli.datagen.sft import decision_answer
    from robotxr1_cli.llm.parsing import parse_decision

    w = win(s_speed=3.4)
    rules, lab = explain(w, "fast")
    cols, lab_c = explain(w, "fast", "columns")
    bare, lab_b = explain(w, "fast", "rule-only")
    assert lab is lab_c is lab_b is True
    assert cols.startswith("s_speed: " + ", ".join(["3.40"] * len(w["samples"])) + ". ") and cols.endswith(rules)
    assert "3.40" not in bare and explain(win(s_speed=-1.0), "fast", "rule-only")[0] == bare  # no window in it
    for style in REASONING:  # every style's answer parses to the label
        assert parse_decision(decision_answer(w, "fast", style)).answer is True
        assert parse_decision(decision_answer(w, "stopped", style)).answer is False
    with pytest.raises(ValueError, match="use one of rules, columns, rule-only"):
        explain(w, "fast", "vibes")


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_parallel_judges_die_with_their_killed_owner(tiny_q5, kill_owner_and_check_workers):
    script = (
        "import time\n"
        "from robotxr1_cli.datagen.labels import read_windows\nfrom robotxr1_cli.paths import TEST_WINDOWS\n"
        "from robotxr1_cli.eval.decision import ParallelJudge, run_eval_decision\n"
        "from robotxr1_cli.llm.roles import LLMOptions\n"
        f"j = ParallelJudge({str(tiny_q5)!r}, LLMOptions(rag_k=0, max_new_tokens=8), 2, threads=1)\n"
        "run_eval_decision(j, read_windows(TEST_WINDOWS, 8))\n"
        "print(' '.join(map(str, j.pids())), flush=True)\n"
        "time.sleep(120)\n"
    )
    kill_owner_and_check_workers(script)


# ---------------------------------------------------------------- the reasoning audit (eval.reasoning)

def _thresholds() -> dict[str, set[float]]:
    """Each fact's thresholds in the rules (both signs where a rule compares its magnitude)."""
    from robotxr1_cli.datagen.labels import ATOMS

    out: dict[str, set[float]] = {}
    for name, magnitude, _, t in ATOMS.values():
        out.setdefault(name, set()).update({t, -t} if magnitude else {t})
    return out


def _shipped_windows():
    from robotxr1_cli.datagen.labels import read_windows
    from robotxr1_cli.paths import TEST_WINDOWS

    return read_windows(TEST_WINDOWS)


@pytest.mark.parametrize("style", ["rules", "columns", "compare"])
def test_the_audit_reads_back_what_explain_states(style):
    """Every shipped test window x instruction: the numbers read out of explain()'s text are the window's to the
    printed 0.01, and the rule on them gives the label except where that rounding crosses a threshold."""
    from robotxr1_cli.datagen.labels import INSTRUCTIONS, decide, explain, facts
    from robotxr1_cli.eval.reasoning import stated

    edges, thresholds = 0, _thresholds()
    for w in _shipped_windows():
        truth = facts(w)
        for key in INSTRUCTIONS:
            text, label = explain(w, key, style)
            v = stated(key, text)
            assert v is not None, text
            for name, x in v.items():
                assert (x == truth[name]) if isinstance(truth[name], (bool, int)) else abs(x - truth[name]) <= 0.0051
            if decide(key, v) != label:  # only a rounding across a threshold may flip it
                edges += 1
                assert any(abs(truth[n] - t) <= 0.005 for n in v if n in thresholds for t in thresholds[n]), text
    assert edges <= 4  # of 1,600 cases


def test_compare_reasoning_writes_each_numbers_side_and_the_verdict():
    from robotxr1_cli.datagen.labels import INSTRUCTIONS, explain
    from robotxr1_cli.datagen.sft import decision_answer
    from robotxr1_cli.llm.parsing import parse_decision

    text, lab = explain(win(s_speed=3.4), "fast", "compare")
    assert lab and "3.40 m/s (> 3)" in text and text.endswith(", so the rule holds.")
    text, lab = explain(win(s_speed=0.05, d_speed=0.2), "stopped", "compare")
    assert not lab and "0.05 m/s (magnitude < 0.1)" in text and "0.20 m/s (magnitude >= 0.1)" in text
    assert text.endswith(", so the rule does not hold.")
    for w in _shipped_windows()[::10]:
        for key in INSTRUCTIONS:
            rules, lab_r = explain(w, key)
            comp, lab_c = explain(w, key, "compare")
            assert lab_r == lab_c and comp.endswith(", so the rule holds." if lab_c else ", so the rule does not hold.")
            assert "(" in comp and comp != rules and parse_decision(decision_answer(w, key, "compare")).answer is lab_c


def _records(windows, answer, style="rules", edit=lambda text: text):
    from robotxr1_cli.datagen.labels import INSTRUCTIONS
    from robotxr1_cli.datagen.sft import decision_answer

    return [{"instruction": text, "window_id": w["id"], "completion": edit(decision_answer(w, key, style)),
             "answer": answer(w, key)} for w in windows for key, text in INSTRUCTIONS.items()]


def test_the_audit_tells_a_base_rate_judge_from_one_that_misreads():
    from robotxr1_cli.eval.reasoning import audit

    ws = _shipped_windows()
    faithful = audit(ws, _records(ws, lambda w, k: w["labels"][k], "compare"))["overall"]
    assert faithful["parsed_pct"] == 100 and faithful["numbers_right_pct"] == 100
    assert faithful["implied_right_pct"] > 99.5 and faithful["answer_right_pct"] == 100
    assert faithful["follows_pct"] == faithful["implied_right_pct"]  # where rounding flips the rule, neither holds
    # the right reasoning, then always False: it reads the window and answers the base rate
    rep = audit(ws, _records(ws, lambda w, k: False))
    for key, c in rep["per_instruction"].items():
        false_pct = round(100 * sum(not w["labels"][key] for w in ws) / len(ws), 2)
        assert c["answer_right_pct"] == false_pct and c["numbers_right_pct"] == 100
        assert abs(c["follows_pct"] - false_pct) <= 1.0 and c["implied_right_pct"] > 98
    # numbers off by a metre (every stated decimal moved): numbers wrong, the answer still the label
    import re

    shifted = audit(ws, _records(ws, lambda w, k: w["labels"][k],
                                 edit=lambda t: re.sub(r"(-?\d+\.\d+)", lambda m: f"{float(m[1]) + 1:.2f}", t)))
    assert shifted["overall"]["numbers_right_pct"] == 0 and shifted["overall"]["answer_right_pct"] == 100
    # no rules sentence at all (another reasoning): nothing parsed, accuracy still counted
    bare = audit(ws[:4], _records(ws[:4], lambda w, k: True, "rule-only"))["overall"]
    assert bare["parsed"] == 0 and bare["numbers_right_pct"] is None and bare["cases"] == 32


def test_the_audit_refuses_completions_of_other_windows_or_instructions():
    from robotxr1_cli.errors import BadData
    from robotxr1_cli.eval.reasoning import audit

    ws = _shipped_windows()
    recs = _records(ws[:2], lambda w, k: True)
    with pytest.raises(BadData, match="not in the windows file"):
        audit(ws[2:], recs)
    with pytest.raises(BadData, match="none of the eight decision instructions"):
        audit(ws, [{**recs[0], "instruction": "Do a barrel roll"}])
    with pytest.raises(BadData, match="without an id or with the same id twice"):
        audit([{k: v for k, v in w.items() if k != "id"} for w in ws], recs)
    with pytest.raises(BadData, match="without an id or with the same id twice"):
        audit(ws[:2] + ws[:1], recs)


def test_the_audit_scores_against_the_stored_labels_as_eval_decision_does():
    from robotxr1_cli.eval.reasoning import audit

    ws = [dict(w) for w in _shipped_windows()[:8]]
    recs = _records(ws, lambda w, k: w["labels"][k])
    ws[0] = {**ws[0], "labels": {k: not v for k, v in ws[0]["labels"].items()}}  # a file whose labels say otherwise
    o = audit(ws, recs)["overall"]
    assert o["answer_right"] == 64 - 8 and o["implied_right"] <= 64 - 8  # the stored label is the one scored
