"""deploy-chat's session: the paper's appendix chat, bad input, slow and failing backends, the event log."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from robotxr1_cli.deploy.answerers import ModelAnswerer, answerer_for
from robotxr1_cli.deploy.commands import handle, run_script
from robotxr1_cli.deploy.session import ChatConfig, ChatSession
from robotxr1_cli.llm.backends.fake import FakeBackend
from robotxr1_cli.llm.roles import LLMOptions, MPCTuner
from robotxr1_cli.params import DEFAULTS
from robotxr1_cli.sources import resolve_source

APPENDIX = ["/perturb", "/wait 10", "Drive smoothly at 2m/s", "/wait 30", "Reverse the car", "/wait 30",
            "Drive normal again", "/wait 30"]


def _segments(session):
    """Mean s_speed after each instruction, from 10 s after it to the next one."""
    ins = [e for e in session.events if e["type"] == "instruction"]
    st = [e for e in session.events if e["type"] == "state"]
    out = []
    for i, e in enumerate(ins):
        end = ins[i + 1]["t"] if i + 1 < len(ins) else session.t
        v = [x["s_speed"] for x in st if e["t"] + 10 <= x["t"] < end]
        out.append(float(np.mean(v)))
    return out


def test_the_papers_appendix_session_with_the_oracle(tmp_path):
    log = tmp_path / "chat.jsonl"
    s = ChatSession(answerer_for(resolve_source("oracle", track="grand_tour")), ChatConfig(track="grand_tour"), log=log)
    try:
        run_script(s, APPENDIX)
    finally:
        s.close()
    smooth_2, reverse, normal = _segments(s)
    assert smooth_2 == pytest.approx(2.0, abs=0.3)
    assert reverse < -0.5
    assert normal > 3.0
    events = [json.loads(x) for x in log.read_text().splitlines()]
    kinds = {e["type"] for e in events}
    assert {"instruction", "answer", "params", "state"} <= kinds
    ts = [e["t"] for e in events]
    # the script waits 100 s; while the twin checks an answer the car drives on at real time
    checks = sum(e["check_s"] for e in events if e["type"] == "verdict")
    assert [e["ok"] for e in events if e["type"] == "verdict"] == [True, True, True]
    assert ts == sorted(ts) and 100.0 - 0.5 <= ts[-1] <= 100.0 + checks + 1.0
    states = [e for e in events if e["type"] == "state"]
    assert len(states) == pytest.approx(10 * ts[-1], abs=5)  # 10 Hz
    assert set(states[0]) == {"type", "t", "s", "d", "s_speed", "d_speed", "ax", "ay", "lap", "crashed"}
    answers = [e for e in events if e["type"] == "answer"]
    assert answers[-1]["params"] == {}  # "normal again": the defaults


def _tuner(script):
    return ModelAnswerer(MPCTuner(FakeBackend(script), LLMOptions(rag_k=0)))


def test_bad_input_leaves_the_car_driving_on_safe_parameters():
    garbage = _tuner(["<answer>new_mpc_params = {'v_max': 'very fast', 'qn': nan}</answer>"])
    s = ChatSession(garbage, ChatConfig(track="oval"))
    try:
        before = dict(s.params)
        for line in ["", "   ", "\x00\x1b[2J\x07", "x" * 10_000]:
            assert handle(s, line)
        handle(s, "/wait 2")
        handle(s, "/wait forever")
        handle(s, "/wait -3")
        handle(s, "/teleport")
        handle(s, "/plot")
        assert s.params == before  # nothing usable came back: the car keeps its parameters
        msgs = [e["text"] for e in s.events if e["type"] == "message"]
        assert any("cut to its first" in m for m in msgs)
        assert any("no usable parameters" in m for m in msgs)
        assert any("/wait takes seconds" in m for m in msgs) and any("unknown command" in m for m in msgs)
        assert not s.sim.collided and s.states[-1]["s_speed"] > 1.0  # still driving
        ins = [e["text"] for e in s.events if e["type"] == "instruction"]
        assert all(t.isprintable() for t in ins) and max(map(len, ins)) == 2000
    finally:
        s.close()


def test_a_hanging_backend_times_out_and_driving_goes_on():
    def slow(_messages):
        time.sleep(2.0)
        return "<answer>new_mpc_params = {'v_max': -1, 'v_min': -2}</answer>"

    s = ChatSession(_tuner(slow), ChatConfig(track="oval", answer_timeout_s=0.3))
    try:
        t0 = s.t
        handle(s, "Reverse the car")
        assert s.t > t0  # the car drove while the model thought
        assert s.params == DEFAULTS
        assert any("no answer after" in e["text"] for e in s.events if e["type"] == "message")
        handle(s, "/wait 1")
        assert s.states[-1]["s_speed"] > 1.0
    finally:
        s.close()


def test_a_dying_backend_is_a_message_not_a_crash():
    def dies(_messages):
        raise RuntimeError("backend process exited")

    s = ChatSession(_tuner(dies), ChatConfig(track="oval"))
    try:
        handle(s, "Reverse the car")
        handle(s, "/wait 1")
        assert any("the model failed (RuntimeError" in e["text"] for e in s.events if e["type"] == "message")
        assert s.params == DEFAULTS and s.states[-1]["s_speed"] > 1.0
        handle(s, "/reset")
        assert s.t == pytest.approx(0.0)
    finally:
        s.close()


def test_decision_role_asks_again_when_the_car_does_not_follow():
    from robotxr1_cli.llm.roles import DecisionJudge

    judge = DecisionJudge(FakeBackend(["<explanation>it is driving forward</explanation>"
                                       "<answer>Adhering to Human: False</answer>"]), LLMOptions(rag_k=0))
    tuner = _tuner(["<answer>new_mpc_params = {'v_min': -2, 'v_max': -1}</answer>"])
    s = ChatSession(tuner, ChatConfig(track="oval", decision_every_s=1.0), judge=judge)
    try:
        handle(s, "Reverse the car")
        handle(s, "/wait 3")
        s.settle_answers()
        decisions = [e for e in s.events if e["type"] == "decision"]
        assert decisions and decisions[0]["answer"] is False and "forward" in decisions[0]["explanation"]
        answers = [e for e in s.events if e["type"] == "answer"]
        assert len(answers) >= 2 and "did not follow this yet" in tuner.tuner.records[-1]["instruction"]
    finally:
        s.close()


def test_a_judge_slower_than_its_checks_does_not_hold_a_script_forever():
    """Each verdict arrives after the next check fell due; a script waits for the instruction's answer, not for them."""
    import threading

    from robotxr1_cli.llm.roles import DecisionJudge

    def slow_judge(_messages):
        time.sleep(0.3)  # 0.3 s of simulated driving at the scripts' pace, longer than decision_every_s
        return "<explanation>unsure</explanation><answer>maybe</answer>"

    judge = DecisionJudge(FakeBackend(slow_judge), LLMOptions(rag_k=0))
    tuner = _tuner(["<answer>new_mpc_params = {'v_min': -2, 'v_max': -1}</answer>"])
    s = ChatSession(tuner, ChatConfig(track="oval", decision_every_s=0.1), judge=judge)
    try:
        done = threading.Event()
        worker = threading.Thread(target=lambda: (run_script(s, ["Reverse the car", "/wait 1", "Drive normal again"]),
                                                  done.set()), daemon=True)
        worker.start()
        worker.join(timeout=60)
        assert done.is_set(), "the script never finished: settle_answers kept waiting for new decision checks"
        assert [e["text"] for e in s.events if e["type"] == "instruction"] == ["Reverse the car", "Drive normal again"]
        assert any(e["type"] == "decision" for e in s.events)
    finally:
        s.close()


def test_an_instruction_waiting_on_a_failed_decision_is_still_asked():
    from robotxr1_cli.llm.roles import DecisionJudge

    def dying_judge(_messages):
        time.sleep(0.2)
        raise RuntimeError("judge process exited")

    judge = DecisionJudge(FakeBackend(dying_judge), LLMOptions(rag_k=0))
    tuner = _tuner(["<answer>new_mpc_params = {'v_min': -2, 'v_max': -1}</answer>"])
    s = ChatSession(tuner, ChatConfig(track="oval", decision_every_s=0.1), judge=judge)
    try:
        run_script(s, ["Drive forward", "/wait 0.2"])  # a decision check is pending after the wait
        assert s.thinking
        run_script(s, ["Reverse the car"])  # waits behind the failing check, then must be asked
        assert any(e["type"] == "answer" and e["instruction"] == "Reverse the car" for e in s.events)
    finally:
        s.close()


def test_cli_script_and_plot(tmp_path, rxr_home):
    script = tmp_path / "s.txt"
    png = tmp_path / "drive.png"
    script.write_text(f"Reverse the car\n/wait 5\n/params\n/plot {png}\n/save {tmp_path / 's.json'}\n/quit\nnever read\n")
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "deploy-chat", "--model", "default", "--track", "oval",
                        "--speed", "0", "--script", str(script)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "you: Reverse the car" in r.stdout and "the defaults" in r.stdout and "never read" not in r.stdout
    # the defaults do not reverse: the twin says so, and the car drives on while it checks
    assert "twin: rejected (you asked to reverse" in r.stdout
    assert png.stat().st_size > 10_000 and 5.0 <= json.loads((tmp_path / "s.json").read_text())["t"] <= 6.5


def test_decision_without_a_language_model_says_what_to_pass():
    r = subprocess.run([sys.executable, "-m", "robotxr1_cli", "deploy-chat", "--model", "oracle", "--decision",
                        "--script", "/dev/null"], capture_output=True, text=True)
    assert r.returncode == 1 and "--judge-model" in r.stderr


BAD_ANSWER = "<answer>new_mpc_params = {'qn': 0, 'qalpha': 0, 'v_min': 5}</answer>"  # an answer that drives into a wall
GOOD_ANSWER = "<answer>new_mpc_params = {'v_min': 1.5, 'v_max': 2.5}</answer>"


def _drive_one_answer(script, verify: bool, retries: int = 0):
    s = ChatSession(_tuner(script), ChatConfig(track="grand_tour", verify=verify, retries=retries))
    try:
        run_script(s, ["/wait 2", "Drive down the middle of the track", "/wait 20"])
    finally:
        s.close()
    return s


def test_without_the_twin_the_bad_answer_hits_a_wall():
    s = _drive_one_answer([BAD_ANSWER], verify=False)
    assert s.params["qn"] == 0 and s.params["v_min"] == 5  # applied as it came
    assert any("hit a wall" in e["text"] for e in s.events if e["type"] == "message")
    assert not [e for e in s.events if e["type"] == "verdict"]


def test_the_twin_rejects_the_bad_answer_and_the_car_never_touches_a_wall(tmp_path):
    s = _drive_one_answer([BAD_ANSWER], verify=True)
    assert s.params == DEFAULTS  # the car kept its parameters
    assert not any(st["crashed"] for st in s.states) and not s.sim.collided
    (v,) = [e for e in s.events if e["type"] == "verdict"]
    assert v["ok"] is False and v["problem"] == "contact" and v["wall"] in ("left wall", "right wall")
    assert 0 < v["ahead_s"] < 30 and v["speed"] > 1 and "would hit the" in v["reason"]
    assert v["check_s"] > 0 and v["params"] == {"qn": 0.0, "qalpha": 0.0, "v_min": 5.0}
    assert any(e["text"].startswith("rejected the answer: the car would hit the") for e in s.events
               if e["type"] == "message")


def test_with_a_retry_the_second_good_answer_is_applied_after_the_reason_reached_the_model():
    backend = FakeBackend([BAD_ANSWER, GOOD_ANSWER])
    s = ChatSession(ModelAnswerer(MPCTuner(backend, LLMOptions(rag_k=0))),
                    ChatConfig(track="grand_tour", verify=True, retries=1))
    try:
        run_script(s, ["/wait 2", "Drive down the middle of the track", "/wait 20"])
    finally:
        s.close()
    verdicts = [e for e in s.events if e["type"] == "verdict"]
    assert [v["ok"] for v in verdicts] == [False, True]
    assert s.params["v_min"] == 1.5 and s.params["v_max"] == 2.5 and s.params["qn"] == DEFAULTS["qn"]
    retry_prompt = backend.calls[1][-1]["content"]
    assert "A simulation check rejected your last answer" in retry_prompt and "would hit the" in retry_prompt
    assert not any(st["crashed"] for st in s.states)


def test_the_twin_rejects_an_answer_that_does_not_reverse_when_asked():
    s = ChatSession(_tuner(["<answer>new_mpc_params = {'v_min': 1, 'v_max': 3}</answer>"]),
                    ChatConfig(track="grand_tour"))
    try:
        run_script(s, ["/wait 2", "Slowly back the vehicle up", "/wait 5"])
    finally:
        s.close()
    (v,) = [e for e in s.events if e["type"] == "verdict"]
    assert v["ok"] is False and v["problem"] == "forward" and "asked to reverse" in v["reason"]
    assert s.params == DEFAULTS
