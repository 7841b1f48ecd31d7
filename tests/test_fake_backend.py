"""The LLM layer's logic through the scripted backend: no torch, no llama.cpp, real parser, rollouts and server."""

import json
import threading

import pytest
from typer.testing import CliRunner

from robotxr1_cli.cli import app
from robotxr1_cli.errors import BackendError, BadConfig, BadData
from robotxr1_cli.llm.backends import load_backend
from robotxr1_cli.llm.backends.base import GenConfig
from robotxr1_cli.llm.backends.fake import FakeBackend
from robotxr1_cli.llm.prompts import mpc_messages
from robotxr1_cli.llm.roles import DecisionJudge, LLMOptions, MPCTuner

REVERSE = "<reasoning>Backwards needs negative speed bounds.</reasoning>\n<answer>new_mpc_params = {'v_min': -2, 'v_max': -1}</answer>"
# the prompt's own text mentions reversing and m/s: rules look at the instruction, its last line
SCRIPT = {"rules": [{"match": r"instruction: [^\n]*(revers|backward|back( the vehicle)? (up|out)|retreat)", "text": REVERSE},
                    {"match": r"instruction: [^\n]*(m/s|meters per second)",
                     "text": "<answer>new_mpc_params = {'v_max': 'fast'}</answer>"}],
          "default": "I would rather not say."}
NO_RAG = LLMOptions(rag_k=0)


@pytest.fixture
def script(tmp_path):
    f = tmp_path / "script.json"
    f.write_text(json.dumps(SCRIPT))
    return f


def test_list_script_cycles_and_truncates():
    b = FakeBackend(["one two three", "four"])
    gens = b.generate([mpc_messages("a"), mpc_messages("b"), mpc_messages("c")], GenConfig(max_new_tokens=2))
    assert [g.text for g in gens] == ["one two", "four", "one two"]
    assert [g.finish_reason for g in gens] == ["length", "stop", "length"]
    assert gens[1].completion_tokens == 1 and gens[0].prompt_tokens > 50


def test_rules_answer_the_last_user_message(script):
    b = load_backend(f"fake:{script}")
    assert b.name == f"fake:{script}"
    (g,) = b.generate([mpc_messages("Reverse the vehicle")], GenConfig())
    assert g.text == REVERSE


@pytest.mark.parametrize("script, match", [
    ([], "at least one"),
    ({"rules": [{"match": "("}]}, "regular expression"),
    (42, "list of completions"),
])
def test_bad_scripts_are_rejected(script, match):
    with pytest.raises(BadConfig, match=match):
        FakeBackend(script)


def test_no_rule_and_no_default_is_a_backend_error():
    b = FakeBackend({"rules": [{"match": "qqqzzz", "text": "y"}]})
    with pytest.raises(BackendError, match="no rule matches"):
        b.generate([mpc_messages("Drive")], GenConfig())


def test_missing_or_broken_script_file(tmp_path):
    with pytest.raises(BadConfig, match="not found"):
        load_backend(f"fake:{tmp_path / 'none.json'}")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(BadConfig, match="not valid JSON"):
        load_backend(f"fake:{bad}")


def test_tuner_parses_and_records_every_answer(script):
    tuner = MPCTuner(load_backend(f"fake:{script}"), NO_RAG)
    recs = tuner.ask_many(["Reverse the car", "Drive at 2 m/s", "Drive smoothly"])
    assert recs[0]["params"] == {"v_min": -2.0, "v_max": -1.0} and recs[0]["format_score"] == 1.0
    assert recs[1]["params"] is None and "v_max" in " ".join(recs[1]["changes"]) + str(recs[1]["error"])
    assert recs[2]["params"] is None and recs[2]["format_score"] == 0.0
    assert len(tuner.records) == 3 and recs[0]["messages"][-1]["content"].endswith("Reverse the car")


def test_eval_control_counts_extraction_failures(script, tmp_path):
    out = tmp_path / "r.json"
    r = CliRunner().invoke(app, ["eval-control", "--model", f"fake:{script}", "--track", "oval", "--prompts", "B'",
                                 "--rag-k", "0", "--workers", "1", "--json", str(out),
                                 "--completions", str(tmp_path / "c.jsonl")])
    assert r.exit_code == 0, r.output
    rep = json.loads(out.read_text())
    # only the five reverse prompts parse; the speed answers carry a string and the rest no dict at all
    assert rep["extraction_failures"] == 15 and rep["rollouts"] == 2
    assert rep["behaviours"]["reverse"]["improvement_pct"] > 90
    assert rep["behaviours"]["speed"]["improvement_pct"] is None and rep["behaviours"]["speed"]["failures"] == 5
    assert rep["improvement_pct"] == pytest.approx(rep["behaviours"]["reverse"]["improvement_pct"])
    assert len((tmp_path / "c.jsonl").read_text().splitlines()) == 20
    # the recorded answers, replayed without the model, score the same; --verify adds the twin's verdicts
    again = tmp_path / "again.json"
    r = CliRunner().invoke(app, ["eval-control", "--model", f"replay:{tmp_path / 'c.jsonl'}", "--track", "oval",
                                 "--prompts", "B'", "--workers", "1", "--verify", "--json", str(again)])
    assert r.exit_code == 0, r.output
    rep2 = json.loads(again.read_text())
    assert rep2["behaviours"] == rep["behaviours"] and rep2["extraction_failures"] == 15
    assert rep2["improvement_pct"] == rep["improvement_pct"]
    # the five reverse answers (v_max -1) reverse, so the twin's reverse check accepts every one
    assert rep2["verified"]["rejected"] == 0
    assert len([p for p in rep2["verified"]["prompts"] if p["ok"]]) == 5


def test_replay_refuses_a_file_of_other_prompts_or_no_completions(tmp_path):
    import subprocess
    import sys

    from robotxr1_cli.env.behaviours import BehaviourPrompt
    from robotxr1_cli.sources import ReplayAnswers, resolve_fixed

    rec = tmp_path / "c.jsonl"
    rec.write_text(json.dumps({"instruction": "Reverse the car", "behaviour": "reverse", "completion": REVERSE}) + "\n")
    src = resolve_fixed(f"replay:{rec}")
    assert isinstance(src, ReplayAnswers)
    assert src.params_for(BehaviourPrompt("reverse", "E_R", 0.0, "Reverse the car ")) == {"v_min": -2.0, "v_max": -1.0}
    # recorded without a behaviour, or asked once for words that two behaviours share: matched by the words alone
    plain = tmp_path / "plain.jsonl"
    plain.write_text(json.dumps({"instruction": "Back up", "completion": REVERSE}) + "\n")
    assert ReplayAnswers(plain).params_for(BehaviourPrompt("smooth", "E_S", 0.0, "Back up")) == {"v_min": -2.0, "v_max": -1.0}
    two = tmp_path / "two.jsonl"
    two.write_text("".join(json.dumps({"instruction": "Back up", "behaviour": b, "completion": c}) + "\n"
                           for b, c in (("reverse", REVERSE), ("reverse", "no answer"))))
    with pytest.raises(BadData, match="a second, different answer"):
        ReplayAnswers(two)
    (tmp_path / "empty.jsonl").write_text("\n")
    with pytest.raises(BadData, match="holds no completions"):
        ReplayAnswers(tmp_path / "empty.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"prompt": "x"}) + "\n")
    for spec, message in ((rec, "has no answer to the centerline prompt"), (bad, "not a completion record")):
        p = subprocess.run([sys.executable, "-m", "robotxr1_cli", "eval-control", "--model", f"replay:{spec}",
                            "--track", "oval", "--workers", "1"], capture_output=True, text=True, timeout=300)
        assert p.returncode == 1 and message in p.stderr and "Traceback" not in p.stderr


def test_decision_judge_and_eval_decision_tables(tmp_path):
    from robotxr1_cli.eval.decision import run_eval_decision
    from robotxr1_cli.files import read_jsonl
    from robotxr1_cli.paths import DATASETS_DIR

    windows = read_jsonl(DATASETS_DIR / "decision" / "test.jsonl")[:10]
    judge = DecisionJudge(FakeBackend(["<answer>Adhering to Human: False</answer>"]), NO_RAG)
    rep = run_eval_decision(judge, windows)
    assert rep["cases"] == 80 and rep["extraction_failures"] == 0
    assert rep["accuracy_pct"] == pytest.approx(rep["always_false_baseline_pct"])  # it is the always-False judge
    garbage = DecisionJudge(FakeBackend(["maybe?"]), NO_RAG)
    assert run_eval_decision(garbage, windows[:2])["extraction_failures"] == 16


def test_distilled_sft_set_drops_what_does_not_parse(script, tmp_path):
    out = tmp_path / "distil.jsonl"
    r = CliRunner().invoke(app, ["generate-sft-dataset", "--role", "mpc", "--teacher", f"fake:{script}",
                                 "--per-behaviour", "3", "--rag-k", "0", "--output", str(out)])
    assert r.exit_code == 0, r.output
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    card = json.loads(out.with_suffix(".card.json").read_text())
    assert {x["behaviour"] for x in rows} == {"reverse"} and len(rows) == 3
    assert card["dropped"]["unparseable"] == 9 and card["rows"] == 3
    assert all(x["messages"][-1]["content"] == REVERSE for x in rows)


def test_served_fake_answers_the_openai_backend(script):
    from robotxr1_cli.deploy.serve import make_server
    from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

    local = load_backend(f"fake:{script}")
    srv = make_server(local, "127.0.0.1", 0, served_name="scripted")
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        remote = OpenAIBackend(f"openai:scripted@http://127.0.0.1:{srv.server_address[1]}/v1", retries=0)
        gens = remote.generate([mpc_messages("Reverse the car"), mpc_messages("Drive smoothly")], GenConfig())
        assert [g.text for g in gens] == [REVERSE, SCRIPT["default"]]
    finally:
        srv.shutdown()
        srv.server_close()


def test_eval_control_retry_asks_again_with_the_twins_reason(tmp_path):
    """--verify --retry: every first answer is rejected (reverse prompts drive forward, the rest stand still); asked
    again with the twin's reason, the model reverses or keeps the defaults, and the twin accepts those."""
    rules = {"rules": [
        {"match": r"(?s)instruction: [^\n]*(revers|backward|back [^\n]*up|retreat).*rejected your last answer",
         "text": "<answer>new_mpc_params = {'v_min': -1.5, 'v_max': -0.5}</answer>"},
        {"match": "rejected your last answer", "text": "<answer>new_mpc_params = {'v_min': 1}</answer>"},  # the default
        {"match": r"instruction: [^\n]*(revers|backward|back [^\n]*up|retreat)",
         "text": "<answer>new_mpc_params = {'v_min': 1, 'v_max': 3}</answer>"}],
        "default": "<answer>new_mpc_params = {'v_min': 0, 'v_max': 0}</answer>"}
    f = tmp_path / "script.json"
    f.write_text(json.dumps(rules))
    out, comp = tmp_path / "r.json", tmp_path / "c.jsonl"
    r = CliRunner().invoke(app, ["eval-control", "--model", f"fake:{f}", "--track", "oval", "--prompts", "B'",
                                 "--rag-k", "0", "--workers", "1", "--verify", "--retry", "1", "--json", str(out),
                                 "--completions", str(comp)])
    assert r.exit_code == 0, r.output
    ver = json.loads(out.read_text())["verified"]
    assert ver["rejected"] == 20 and ver["reasons"] == {"forward": 5, "stall": 15}
    assert ver["improvement_pct"] == 0.0  # every answer rejected: the defaults everywhere
    rt = ver["retry"]
    assert rt["retries"] == 1 and rt["asked_again"] == 20 and rt["accepted_after_retry"] == 20 and rt["rejected"] == 0
    assert rt["behaviours"]["reverse"]["improvement_pct"] > 50  # the second answers reverse
    assert rt["behaviours"]["centerline"]["improvement_pct"] == 0.0  # the defaults, asked for by the model this time
    assert all("simulation check rejected" not in p["prompt"] for p in rt["prompts"])  # scored on the prompt as set
    asked = [json.loads(line)["instruction"] for line in comp.read_text().splitlines()]
    assert len(asked) == 40 and sum("rejected your last answer" in a for a in asked) == 20
    assert "overall improvement with the twin and up to 1 retries" in r.output
    for extra, message in ((["--model", f"replay:{comp}", "--verify", "--retry", "1"], "hold only the first answers"),
                           (["--model", f"fake:{f}", "--retry", "1"], "add --verify"),
                           (["--model", f"fake:{f}", "--twin-min-speed", "0.3"], "add --verify"),
                           (["--model", f"fake:{f}", "--verify", "--twin-min-speed", "-1"], "--twin-min-speed must be")):
        r = CliRunner().invoke(app, ["eval-control", "--track", "oval", "--workers", "1", *extra])
        assert r.exit_code != 0 and message in (r.output + str(r.exception)), (extra, r.output)
