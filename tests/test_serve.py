"""rxr serve with the official openai client: plain and streamed answers, protocol details, keys, the queue."""

import json
import threading
import time
import urllib.error
import urllib.request

import pytest
from openai import APIStatusError, AuthenticationError, BadRequestError, OpenAI

from robotxr1_cli.deploy.serve import make_server
from robotxr1_cli.llm.backends.fake import FakeBackend

ANSWER = "<reasoning>Backwards needs negative speed bounds.</reasoning> <answer>new_mpc_params = {'v_min': -2, 'v_max': -1}</answer>"
MSGS = [{"role": "user", "content": "Reverse the car"}]


class Served:
    def __init__(self, backend, **kw):
        self.lines: list[str] = []
        self.srv = make_server(backend, "127.0.0.1", 0, served_name="tiny", log=self.lines.append, **kw)
        self.th = threading.Thread(target=self.srv.serve_forever, daemon=True)
        self.th.start()
        self.url = f"http://127.0.0.1:{self.srv.server_address[1]}/v1"

    def client(self, key="none", **kw):
        return OpenAI(base_url=self.url, api_key=key, max_retries=0, **kw)

    def close(self):
        self.srv.shutdown()
        self.srv.server_close()


@pytest.fixture
def served():
    s = Served(FakeBackend([ANSWER]))
    yield s
    s.close()


def _stream_text(client, **kw):
    chunks = list(client.chat.completions.create(model="tiny", messages=MSGS, stream=True, **kw))
    text = "".join(c.choices[0].delta.content or "" for c in chunks if c.choices)
    return text, chunks


def test_streamed_text_equals_the_plain_answer(served):
    c = served.client()
    plain = c.chat.completions.create(model="tiny", messages=MSGS)
    text, chunks = _stream_text(c, stream_options={"include_usage": True})
    assert plain.choices[0].message.content == ANSWER == text
    assert chunks[0].choices[0].delta.role == "assistant"
    assert len([ch for ch in chunks if ch.choices and ch.choices[0].delta.content]) > 5  # deltas, not one lump
    finals = [ch for ch in chunks if ch.choices and ch.choices[0].finish_reason]
    assert len(finals) == 1 and finals[0].choices[0].finish_reason == "stop"
    assert chunks[-1].choices == [] and chunks[-1].usage.completion_tokens == plain.usage.completion_tokens
    assert len({ch.id for ch in chunks}) == 1


def test_every_response_has_its_own_id_and_created_time(served):
    c = served.client()
    a = c.chat.completions.create(model="tiny", messages=MSGS)
    b = c.chat.completions.create(model="tiny", messages=MSGS)
    assert a.id != b.id and a.id.startswith("chatcmpl-") and abs(a.created - time.time()) < 60


@pytest.mark.parametrize("kw, field", [
    ({"max_tokens": -5}, "max_tokens"),
    ({"max_tokens": 10**9}, "max_tokens"),
    ({"temperature": 3.5}, "temperature"),
    ({"top_p": 0}, "top_p"),
    ({"top_p": 1.5}, "top_p"),
])
def test_out_of_range_fields_get_400_naming_the_field(served, kw, field):
    with pytest.raises(BadRequestError) as e:
        served.client().chat.completions.create(model="tiny", messages=MSGS, **kw)
    assert e.value.status_code == 400 and field in str(e.value)


def test_api_key_is_required_and_never_logged():
    s = Served(FakeBackend([ANSWER]), api_key="s3cret-key")
    try:
        with pytest.raises(AuthenticationError):
            s.client("wrong").chat.completions.create(model="tiny", messages=MSGS)
        req = urllib.request.Request(s.url + "/chat/completions", data=json.dumps({"messages": MSGS}).encode(),
                                     headers={"Content-Type": "application/json"})  # no Authorization at all
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req)
        assert e.value.code == 401
        ok = s.client("s3cret-key").chat.completions.create(model="tiny", messages=MSGS)
        assert ok.choices[0].message.content == ANSWER
        assert json.loads(urllib.request.urlopen(s.url.rsplit("/v1", 1)[0] + "/health").read())["status"] == "ok"
        assert s.lines and not any("s3cret" in line for line in s.lines)
    finally:
        s.close()


def _race(served, n):
    """n simultaneous streaming clients; each ends with its text or the HTTP status it got."""
    out = [None] * n

    def one(i):
        try:
            out[i] = _stream_text(served.client())[0]
        except APIStatusError as e:
            out[i] = e.status_code

    ths = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in ths:
        t.start()
    for t in ths:
        t.join(60)
    return out


def test_six_streaming_clients_all_finish_with_the_default_queue():
    s = Served(FakeBackend([ANSWER], delay_s=0.01))
    try:
        assert _race(s, 6) == [ANSWER] * 6
    finally:
        s.close()


def test_clients_beyond_the_queue_get_503_at_once():
    s = Served(FakeBackend([ANSWER], delay_s=0.05), max_queue=2)
    try:
        t = time.perf_counter()
        out = _race(s, 6)
        assert sorted(map(str, out)) == sorted([ANSWER, ANSWER] + ["503"] * 4)
        assert time.perf_counter() - t < 10
        req = urllib.request.Request(s.url + "/chat/completions", data=json.dumps({"messages": MSGS}).encode(),
                                     headers={"Content-Type": "application/json"})
        assert urllib.request.urlopen(req).status == 200  # the queue drained
    finally:
        s.close()


def test_a_client_killed_mid_stream_stops_its_generation():
    words = {"n": 0}
    long_answer = " ".join(f"w{i}" for i in range(400))

    def counted(_messages):
        words["n"] += 1
        return long_answer

    backend = FakeBackend(counted, delay_s=0.01)
    s = Served(backend)
    try:
        import http.client

        conn = http.client.HTTPConnection("127.0.0.1", s.srv.server_address[1])
        conn.request("POST", "/v1/chat/completions", json.dumps({"messages": MSGS, "stream": True}),
                     {"Content-Type": "application/json"})
        resp = conn.getresponse()
        resp.fp.readline()
        resp.close()  # the client goes away after the first event
        conn.close()
        t = time.perf_counter()
        nxt = s.client().chat.completions.create(model="tiny", messages=MSGS, max_tokens=3)
        assert nxt.choices[0].message.content == "w0 w1 w2"
        assert time.perf_counter() - t < 3.5  # the killed stream (400 words x 10 ms) did not run to its end first
    finally:
        s.close()


@pytest.mark.parametrize("role", [None, "mpc"])
def test_gguf_streamed_equals_plain_greedy(tiny_f16, role):
    from robotxr1_cli.llm.backends.gguf import GGUFBackend
    from robotxr1_cli.llm.prompts import mpc_messages

    backend = GGUFBackend(tiny_f16)
    s = Served(backend, role=role)
    try:
        c = s.client()
        msgs = mpc_messages("Drive smoothly")
        plain = c.chat.completions.create(model="tiny", messages=msgs, max_tokens=40).choices[0].message.content
        chunks = list(c.chat.completions.create(model="tiny", messages=msgs, max_tokens=40, stream=True))
        streamed = "".join(ch.choices[0].delta.content or "" for ch in chunks if ch.choices)
        assert streamed == plain and len(plain) > 0
        if role:
            assert "<answer>" in plain and "new_mpc_params = {" in plain  # the grammar holds in a stream too
    finally:
        s.close()
        backend.close()


def test_hf_streamed_equals_plain_greedy(tiny_dir):
    from robotxr1_cli.llm.backends.hf import HFBackend
    from robotxr1_cli.llm.prompts import mpc_messages

    s = Served(HFBackend(str(tiny_dir)))
    try:
        c = s.client()
        msgs = mpc_messages("Reverse the car")
        plain = c.chat.completions.create(model="tiny", messages=msgs, max_tokens=24).choices[0].message.content
        streamed, chunks = "", list(c.chat.completions.create(model="tiny", messages=msgs, max_tokens=24, stream=True))
        streamed = "".join(ch.choices[0].delta.content or "" for ch in chunks if ch.choices)
        assert streamed == plain and len(plain) > 0
    finally:
        s.close()


def test_bad_body_and_unknown_route(served):
    base = served.url
    for data, code in ((b"{not json", 400), (json.dumps({"messages": []}).encode(), 400)):
        req = urllib.request.Request(base + "/chat/completions", data=data, headers={"Content-Type": "application/json"})
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req)
        assert e.value.code == code
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(base + "/nowhere")
    assert e.value.code == 404


def test_verify_adds_the_twins_verdict_to_plain_and_streamed_answers():
    from robotxr1_cli.deploy.serve import TwinVerifier

    bad = "<answer>new_mpc_params = {'qn': 0, 'qalpha': 0, 'v_min': 5}</answer>"
    script = {"rules": [{"match": "middle", "text": bad}, {"match": "Reverse", "text": ANSWER}],
              "default": "I would rather not say."}
    s = Served(FakeBackend(script), verifier=TwinVerifier("grand_tour"))
    try:
        c = s.client()
        raw = c.chat.completions.with_raw_response.create(
            model="tiny", messages=[{"role": "user", "content": "Drive in the middle of the track"}])
        verdict = json.loads(raw.http_response.text)["rxr_verdict"]
        assert verdict["ok"] is False and verdict["kind"] == "contact" and verdict["track"] == "grand_tour"
        assert "would hit the" in verdict["reason"] and verdict["params"] == {"qn": 0.0, "qalpha": 0.0, "v_min": 5.0}
        ok = json.loads(c.chat.completions.with_raw_response.create(model="tiny", messages=MSGS).http_response.text)
        assert ok["rxr_verdict"]["ok"] is True and ok["rxr_verdict"]["driven_m"] < 0  # it reversed
        none = json.loads(c.chat.completions.with_raw_response.create(
            model="tiny", messages=[{"role": "user", "content": "hello"}]).http_response.text)
        assert none["rxr_verdict"]["ok"] is None and "no MPC parameters" in none["rxr_verdict"]["reason"]
        chunks = list(c.chat.completions.create(model="tiny", messages=MSGS, stream=True))
        last = chunks[-1].model_extra["rxr_verdict"]
        assert last["ok"] is True and chunks[-1].choices == []
    finally:
        s.close()


def test_shutdown_never_frees_the_model_under_a_running_request():
    from robotxr1_cli.deploy.serve import close_backend

    class Slow(FakeBackend):
        closed = 0

        def close(self):
            self.closed += 1

    backend = Slow([ANSWER], delay_s=0.2)  # about 3 s of streamed words
    s = Served(backend)
    try:
        th = threading.Thread(target=lambda: _stream_text(s.client()), daemon=True)
        th.start()
        deadline = time.time() + 10
        while not backend.calls and time.time() < deadline:
            time.sleep(0.01)
        assert backend.calls  # generating now
        assert close_backend(s.srv, backend, wait_s=0.1) is False and backend.closed == 0
        th.join(30)
        assert close_backend(s.srv, backend, wait_s=0.1) is True and backend.closed == 1
        assert not s.srv.model_lock.acquire(timeout=0.1)  # a queued request never reaches the freed model
    finally:
        s.close()
