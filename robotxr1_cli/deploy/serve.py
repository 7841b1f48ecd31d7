"""`rxr serve`: an OpenAI-compatible chat-completions server for any rxr backend.

Serves a GGUF file or a Hugging Face model on ``POST /v1/chat/completions``
and ``GET /v1/models`` with the standard library's threading HTTP server.
One model, one request at a time (a lock), which is what a robot's on-board
computer runs; use vLLM or llama.cpp's server for throughput.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

from robotxr1_cli.llm.backends.base import GenConfig

MAX_BODY = 1 << 20


def make_server(backend, host: str = "127.0.0.1", port: int = 8000, served_name: str | None = None,
                log=None, role: str | None = None) -> ThreadingHTTPServer:
    """``role`` ('mpc' | 'decision'): constrain every answer with that role's grammar (GGUF backends)."""
    lock = threading.Lock()
    name = served_name or getattr(backend, "name", "rxr")

    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"

        def log_message(self, fmt, *args):  # quiet by default
            if log:
                log(fmt % args)

        def _send(self, code: int, obj: dict):
            body = json.dumps(obj).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def _error(self, code: int, msg: str):
            self._send(code, {"error": {"message": msg, "type": "invalid_request_error" if code < 500 else "server_error"}})

        def do_GET(self):
            if self.path.rstrip("/") in ("/v1/models", "/models"):
                self._send(200, {"object": "list", "data": [{"id": name, "object": "model", "owned_by": "rxr"}]})
            elif self.path.rstrip("/") in ("/health", ""):
                self._send(200, {"status": "ok"})
            else:
                self._error(404, f"no route {self.path}")

        def do_POST(self):
            if self.path.rstrip("/") not in ("/v1/chat/completions", "/chat/completions"):
                return self._error(404, f"no route {self.path}; use /v1/chat/completions")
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
            msgs = req.get("messages") if isinstance(req, dict) else None
            if not isinstance(msgs, list) or not msgs or not all(
                    isinstance(m, dict) and isinstance(m.get("role"), str) and isinstance(m.get("content"), str) for m in msgs):
                return self._error(400, "'messages' must be a non-empty list of {role, content} strings")
            model = req.get("model", name)
            if model not in (name, "rxr", None):
                return self._error(404, f"model '{model}' is not served here; this server serves '{name}'")
            try:
                cfg = GenConfig(max_new_tokens=max(1, min(int(req.get("max_tokens") or 512), 4096)),
                                temperature=max(0.0, float(req.get("temperature") or 0.0)),
                                top_p=float(req.get("top_p") or 1.0), seed=int(req.get("seed") or 0), role=role)
            except (TypeError, ValueError):
                return self._error(400, "max_tokens, temperature, top_p and seed must be numbers")
            with lock:
                try:
                    g = backend.generate([msgs], cfg)[0]
                except Exception as e:  # the server must answer, not die
                    return self._error(500, f"generation failed: {type(e).__name__}: {e}")
            self._send(200, {
                "id": "chatcmpl-rxr", "object": "chat.completion", "model": name,
                "choices": [{"index": 0, "message": {"role": "assistant", "content": g.text}, "finish_reason": g.finish_reason}],
                "usage": {"prompt_tokens": g.prompt_tokens, "completion_tokens": g.completion_tokens,
                          "total_tokens": g.prompt_tokens + g.completion_tokens},
            })

    return ThreadingHTTPServer((host, port), Handler)
