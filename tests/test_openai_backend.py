"""The OpenAI-compatible backend against real local HTTP servers (rxr serve on the tiny model)."""

import socket
import threading
import time

import pytest

from robotxr1_cli.errors import BackendError
from robotxr1_cli.llm.backends.base import GenConfig
from robotxr1_cli.llm.prompts import mpc_messages


@pytest.fixture(scope="module")
def server(tiny_f16):
    from robotxr1_cli.deploy.serve import make_server
    from robotxr1_cli.llm.backends.gguf import GGUFBackend

    backend = GGUFBackend(tiny_f16)
    srv = make_server(backend, "127.0.0.1", 0, served_name="tiny")
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}/v1", backend
    srv.shutdown()
    srv.server_close()
    backend.close()


def test_chat_completion_round_trip(server):
    from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

    url, local = server
    b = OpenAIBackend(f"openai:tiny@{url}", retries=0)
    msgs = [mpc_messages("Drive smoothly"), mpc_messages("Reverse the car")]
    gens = b.generate(msgs, GenConfig(max_new_tokens=24))
    direct = local.generate(msgs, GenConfig(max_new_tokens=24))
    assert [g.text for g in gens] == [g.text for g in direct]  # greedy over HTTP equals greedy in-process
    assert gens[0].prompt_tokens == direct[0].prompt_tokens > 100
    assert gens[0].completion_tokens == direct[0].completion_tokens


def test_unknown_model_is_an_immediate_error_and_hides_the_key(server):
    from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

    url, _ = server
    b = OpenAIBackend(f"openai:gpt-4o@{url}", api_key="sk-secret-123", retries=3, backoff=5)
    t = time.perf_counter()
    with pytest.raises(BackendError, match="HTTP 404") as e:
        b.generate([mpc_messages("x")], GenConfig(max_new_tokens=4))
    assert time.perf_counter() - t < 4  # a 404 is not retried
    assert "sk-secret-123" not in str(e.value) and "sk-secret-123" not in repr(b)


def test_server_rejects_bad_requests(server):
    import json
    import urllib.error
    import urllib.request

    url, _ = server
    req = urllib.request.Request(f"{url}/chat/completions", data=json.dumps({"messages": "hi"}).encode(),
                                 headers={"Content-Type": "application/json"}, method="POST")
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=10)
    assert e.value.code == 400
    with urllib.request.urlopen(f"{url}/models", timeout=10) as r:
        assert json.loads(r.read())["data"][0]["id"] == "tiny"


def test_timeout_is_retried_then_reported():
    """A server that accepts connections and never answers."""
    from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    conns = []
    stop = threading.Event()

    def accept():
        s.settimeout(0.2)
        while not stop.is_set():
            try:
                conns.append(s.accept()[0])
            except OSError:
                pass

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    try:
        b = OpenAIBackend(f"openai:tiny@http://127.0.0.1:{s.getsockname()[1]}/v1", timeout=0.5, retries=1, backoff=0.1)
        with pytest.raises(BackendError, match="no answer within 0.5 s after 2 attempts"):
            b.generate([mpc_messages("x")], GenConfig(max_new_tokens=4))
        assert len(conns) == 2  # one retry
    finally:
        stop.set()
        th.join()
        s.close()


def test_connection_refused_and_bad_specs():
    from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    b = OpenAIBackend(f"openai:tiny@http://127.0.0.1:{port}/v1", retries=1, backoff=0.05)
    with pytest.raises(BackendError, match="cannot reach the server"):
        b.generate([mpc_messages("x")], GenConfig(max_new_tokens=4))
    with pytest.raises(BackendError, match="names no model"):
        OpenAIBackend("openai:@http://x")
    with pytest.raises(BackendError, match="must start with http"):
        OpenAIBackend("openai:m@ftp://x")


def test_openai_without_key_says_how_to_fix(monkeypatch):
    from robotxr1_cli.llm.backends.openai_http import OpenAIBackend

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    with pytest.raises(BackendError, match="OPENAI_API_KEY is not set"):
        OpenAIBackend("openai:gpt-4o")
