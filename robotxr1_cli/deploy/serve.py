"""`rxr serve`: an OpenAI-compatible chat-completions server for any rxr backend.

Serves a GGUF file or a Hugging Face model on ``POST /v1/chat/completions``
(plain JSON, or server-sent events with ``"stream": true``), ``GET
/v1/models`` and ``GET /health``, with the standard library's threading
HTTP server. One model answers one request at a time; the others wait in a
queue of ``max_queue`` (running one included), and past it the server
answers 503 with ``Retry-After`` at once. A client that disconnects
mid-stream stops its generation. With an API key, a request without
``Authorization: Bearer KEY`` gets 401; the key is never logged. What a
robot's on-board computer runs; use vLLM or llama.cpp's server for
throughput.
"""

from __future__ import annotations

import hmac
import json
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from robotxr1_cli.llm.backends.base import GenConfig

MAX_BODY = 1 << 20
MAX_TOKENS = 32768
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address or name (127.x, ::1, localhost)."""
    return host in LOOPBACK or host.startswith("127.")


class _Queue:
    """Admission control: at most ``size`` requests in the server (running and waiting)."""

    def __init__(self, size: int):
        self.size, self.n, self.cond = size, 0, threading.Condition()
        self.model = threading.Lock()

    def enter(self) -> bool:
        """Admit one request: True and counted in, or False at once when ``size`` are already in."""
        with self.cond:
            if self.n >= self.size:
                return False
            self.n += 1
            return True

    def leave(self) -> None:
        with self.cond:
            self.n -= 1


def _config(req: dict, role: str | None) -> tuple[GenConfig | None, str | None]:
    """The generation settings of a request, or the error naming the field that is wrong."""
    def num(field, default, kind=float):
        v = req.get(field)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind is int and not float(v).is_integer()):
            raise ValueError(f"'{field}' must be a{'n integer' if kind is int else ' number'}")
        return kind(v)

    try:
        max_tokens = num("max_completion_tokens", None, int) or num("max_tokens", 512, int)
        temperature = num("temperature", 0.0)
        top_p = num("top_p", 1.0)
        seed = num("seed", 0, int)
    except ValueError as e:
        return None, str(e)
    if not 1 <= max_tokens <= MAX_TOKENS:
        return None, f"'max_tokens' must be between 1 and {MAX_TOKENS}, got {max_tokens}"
    if not 0.0 <= temperature <= 2.0:
        return None, f"'temperature' must be between 0 and 2, got {temperature}"
    if not 0.0 < top_p <= 1.0:
        return None, f"'top_p' must be in (0, 1], got {top_p}"
    return GenConfig(max_new_tokens=max_tokens, temperature=temperature, top_p=top_p, seed=seed, role=role), None


class TwinVerifier:
    """``serve --twin-track TRACK``: each answer's MPC parameters checked on the digital twin of that track.

    The server does not know the client's car, so the check starts where the training rollouts start (on the
    raceline at the straightest stretch, at the default parameters' speed) and drives one lap ahead.
    """

    def __init__(self, track: str):
        from robotxr1_cli.env.rollout import RolloutConfig
        from robotxr1_cli.env.twin import twin_at_start

        self.roller, self.twin = twin_at_start(RolloutConfig(track=track, protocol="train"))
        self.track = track
        self._lock = threading.Lock()

    def __call__(self, msgs: list[dict], text: str) -> dict:
        from robotxr1_cli.env.twin import Intent, intent_of_instruction
        from robotxr1_cli.eval.answers import instruction_of
        from robotxr1_cli.llm.parsing import parse_mpc

        parsed = parse_mpc(text)
        if not parsed.params:
            return {"track": self.track, "ok": None, "reason": f"no MPC parameters in the answer ({parsed.error})"}
        users = [m["content"] for m in msgs if m["role"] == "user"]
        intent = intent_of_instruction(instruction_of(users[-1])) if users else Intent()
        with self._lock:  # one twin, one check at a time
            v = self.twin.check_from(self.roller.sim, self.roller.mpc, parsed.params, intent)
        return {"track": self.track, "params": parsed.params, **v.to_dict()}


def make_server(backend, host: str = "127.0.0.1", port: int = 8000, served_name: str | None = None,
                log=None, role: str | None = None, api_key: str | None = None, max_queue: int = 16,
                verifier: TwinVerifier | None = None) -> ThreadingHTTPServer:
    """``role`` ('mpc' | 'decision'): constrain every answer with that role's grammar (GGUF backends).

    ``verifier``: add the twin's verdict on the answer's parameters as ``rxr_verdict`` (a last event when streaming).
    """
    name = served_name or getattr(backend, "name", "rxr")
    queue = _Queue(max(1, max_queue))

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, fmt, *args):  # quiet by default; the request line never holds the key
            if log:
                log(fmt % args)

        def _send(self, code: int, obj: dict, headers: dict | None = None):
            body = json.dumps(obj).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(body)

        def _error(self, code: int, msg: str, param: str | None = None, headers: dict | None = None):
            kind = {401: "authentication_error", 503: "overloaded"}.get(code,
                                                                       "invalid_request_error" if code < 500 else "server_error")
            self._send(code, {"error": {"message": msg, "type": kind, "param": param, "code": None}}, headers)

        def _authorized(self) -> bool:
            if not api_key:
                return True
            got = self.headers.get("Authorization", "")
            ok = got.startswith("Bearer ") and hmac.compare_digest(got[7:].strip().encode(), api_key.encode())
            if not ok:
                self._error(401, "missing or wrong API key: send 'Authorization: Bearer KEY'")
            return ok

        def do_GET(self):
            path = self.path.rstrip("/")
            if path in ("/health", ""):
                return self._send(200, {"status": "ok", "model": name, "queued": queue.n, "max_queue": queue.size})
            if not self._authorized():
                return
            if path in ("/v1/models", "/models"):
                self._send(200, {"object": "list", "data": [{"id": name, "object": "model", "owned_by": "rxr",
                                                             "created": 0}]})
            else:
                self._error(404, f"no route {self.path}")

        def do_POST(self):
            if self.path.rstrip("/") not in ("/v1/chat/completions", "/chat/completions"):
                return self._error(404, f"no route {self.path}; use /v1/chat/completions")
            if not self._authorized():
                return
            try:
                n = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                return self._error(400, "bad Content-Length")
            if n <= 0 or n > MAX_BODY:
                return self._error(413 if n > MAX_BODY else 400, "request body missing or too large")
            try:
                req = json.loads(self.rfile.read(n))
            except (json.JSONDecodeError, UnicodeDecodeError):
                return self._error(400, "request body is not JSON")
            if not isinstance(req, dict):
                return self._error(400, "request body must be a JSON object")
            msgs = req.get("messages")
            if not isinstance(msgs, list) or not msgs or not all(
                    isinstance(m, dict) and isinstance(m.get("role"), str) and isinstance(m.get("content"), str) for m in msgs):
                return self._error(400, "'messages' must be a non-empty list of {role, content} strings", "messages")
            model = req.get("model", name)
            if model not in (name, "rxr", None):
                return self._error(404, f"model '{model}' is not served here; this server serves '{name}'", "model")
            cfg, problem = _config(req, role)
            if cfg is None or problem is not None:
                problem = problem or "bad request"
                return self._error(400, problem, problem.split("'")[1] if "'" in problem else "")
            stream = bool(req.get("stream"))
            usage_chunk = stream and bool((req.get("stream_options") or {}).get("include_usage"))
            if not queue.enter():
                return self._error(503, f"the server is busy ({queue.size} requests queued); retry shortly",
                                   headers={"Retry-After": "1"})
            try:
                rid, created = f"chatcmpl-{uuid.uuid4().hex[:24]}", int(time.time())
                if stream:
                    self._stream(msgs, cfg, rid, created, usage_chunk)
                else:
                    with queue.model:
                        try:
                            g = backend.generate([msgs], cfg)[0]
                        except Exception as e:  # the server must answer, not die
                            return self._error(500, f"generation failed: {type(e).__name__}: {e}")
                    body = {
                        "id": rid, "object": "chat.completion", "created": created, "model": name,
                        "choices": [{"index": 0, "message": {"role": "assistant", "content": g.text},
                                     "finish_reason": g.finish_reason}],
                        "usage": _usage(g),
                    }
                    if verifier is not None:
                        body["rxr_verdict"] = verifier(msgs, g.text)
                    self._send(200, body)
            finally:
                queue.leave()

        def _stream(self, msgs, cfg: GenConfig, rid: str, created: int, usage_chunk: bool):
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("Connection", "close")
            self.end_headers()
            self.close_connection = True
            alive = True

            def event(obj) -> bool:
                nonlocal alive
                if not alive:
                    return False
                try:
                    self.wfile.write(b"data: " + (obj if isinstance(obj, bytes) else json.dumps(obj).encode()) + b"\n\n")
                    self.wfile.flush()
                except (BrokenPipeError, ConnectionResetError, OSError):
                    alive = False  # the client went away: stop generating for it
                return alive

            def chunk(delta: dict, finish=None) -> dict:
                return {"id": rid, "object": "chat.completion.chunk", "created": created, "model": name,
                        "choices": [{"index": 0, "delta": delta, "finish_reason": finish}]}

            with queue.model:
                if not event(chunk({"role": "assistant", "content": ""})):
                    return
                cfg.on_text = lambda piece: event(chunk({"content": piece}))
                try:
                    g = backend.generate([msgs], cfg)[0]
                except Exception as e:
                    event({"error": {"message": f"generation failed: {type(e).__name__}: {e}", "type": "server_error"}})
                    return
            if not alive:
                return
            event(chunk({}, g.finish_reason))
            if usage_chunk:
                event({"id": rid, "object": "chat.completion.chunk", "created": created, "model": name, "choices": [],
                       "usage": _usage(g)})
            if verifier is not None:
                event({"id": rid, "object": "chat.completion.chunk", "created": created, "model": name, "choices": [],
                       "rxr_verdict": verifier(msgs, g.text)})
            event(b"[DONE]")

    srv = ThreadingHTTPServer((host, port), Handler)
    srv.daemon_threads = True  # a stuck client never holds the process at exit
    srv.model_lock = queue.model  # type: ignore[attr-defined]  # held while a request generates (close_backend)
    return srv


def stop_on_signals() -> None:
    """Ctrl-C (SIGINT) and SIGTERM end ``serve_forever`` cleanly (KeyboardInterrupt), also when the server was started
    from a context that ignores SIGINT: a shell's background job inherits SIGINT ignored, and Python then installs
    no handler, so the server could not be stopped but by SIGKILL. Call it from the main thread."""
    import signal

    def stop(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)


def close_backend(srv: ThreadingHTTPServer, backend, wait_s: float = 2.0) -> bool:
    """Free the model at shutdown unless a request is still generating with it (freeing it under a running decode
    can hang or crash the process; the exit frees it then). True when it was closed; the model's lock then stays
    held, so a request still queued for it waits instead of generating on a freed model."""
    lock = getattr(srv, "model_lock", None)
    if lock is not None and not lock.acquire(timeout=wait_s):
        return False
    try:
        backend.close()
    except BaseException:
        if lock is not None:
            lock.release()
        raise
    return True


def _usage(g) -> dict:
    return {"prompt_tokens": g.prompt_tokens, "completion_tokens": g.completion_tokens,
            "total_tokens": g.prompt_tokens + g.completion_tokens}
