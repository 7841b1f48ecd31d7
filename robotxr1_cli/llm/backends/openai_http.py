"""Any OpenAI-compatible chat-completions server: ``openai:MODEL[@BASE_URL]``.

GPT-4o on api.openai.com with ``OPENAI_API_KEY``; vLLM, llama.cpp's server,
``rxr serve`` and others locally (``openai:tiny@http://127.0.0.1:8000/v1``).
Timeouts and retries with exponential back-off on connection errors, 429 and
5xx; other HTTP errors fail at once with the server's message. The API key is
sent in a header and never printed or logged.
"""

from __future__ import annotations

import json
import os
import socket
import time
import urllib.error
import urllib.request
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

from robotxr1_cli.errors import BackendError
from robotxr1_cli.llm.backends.base import GenConfig, Generation, Messages

DEFAULT_BASE = "https://api.openai.com/v1"
RETRY_STATUS = {408, 409, 429, 500, 502, 503, 504}


def parse_spec(spec: str) -> tuple[str, str]:
    """(model, base URL) of an ``openai:MODEL[@URL]`` spec; the URL defaults to ``$OPENAI_BASE_URL``, else OpenAI."""
    body = spec[len("openai:"):] if spec.startswith("openai:") else spec
    model, _, base = body.partition("@")
    if not model:
        raise BackendError(f"'{spec}' names no model; use openai:MODEL or openai:MODEL@http://host:port/v1")
    base = (base or os.environ.get("OPENAI_BASE_URL") or DEFAULT_BASE).rstrip("/")
    if not base.startswith(("http://", "https://")):
        raise BackendError(f"base URL '{base}' must start with http:// or https://")
    return model, base


class OpenAIBackend:
    """A model behind an OpenAI-compatible chat-completions server, with timeouts and retries with back-off."""

    def __init__(self, spec: str, api_key: str | None = None, timeout: float = 60.0, retries: int = 3,
                 concurrency: int = 4, backoff: float = 1.0):
        self.model, self.base = parse_spec(spec)
        self.name = f"openai:{self.model}@{self.base}"
        self._key = api_key if api_key is not None else os.environ.get("OPENAI_API_KEY", "")
        if self.base == DEFAULT_BASE and not self._key:
            raise BackendError("OPENAI_API_KEY is not set; export it, or point at a local server with openai:MODEL@http://host:port/v1")
        self.timeout, self.retries, self.concurrency, self.backoff = timeout, retries, concurrency, backoff

    def __repr__(self) -> str:  # never show the key
        return f"OpenAIBackend({self.name!r})"

    def _redact(self, text: str) -> str:
        return text.replace(self._key, "***") if self._key else text

    def _post(self, payload: dict) -> dict:
        data = json.dumps(payload).encode()
        headers = {"Content-Type": "application/json"}
        if self._key:
            headers["Authorization"] = f"Bearer {self._key}"
        url = f"{self.base}/chat/completions"
        last = "no attempt"
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(self.backoff * 2 ** (attempt - 1))
            req = urllib.request.Request(url, data=data, headers=headers, method="POST")
            try:
                with urllib.request.urlopen(req, timeout=self.timeout) as r:
                    return json.loads(r.read().decode())
            except urllib.error.HTTPError as e:
                body = e.read().decode(errors="replace")[:300]
                try:
                    body = json.loads(body).get("error", {}).get("message", body)
                except (json.JSONDecodeError, AttributeError):
                    pass
                last = f"HTTP {e.code}: {self._redact(str(body))}"
                if e.code not in RETRY_STATUS:
                    raise BackendError(f"{self.name}: {last}") from None
            except (socket.timeout, TimeoutError):
                last = f"no answer within {self.timeout:g} s"
            except urllib.error.URLError as e:
                last = f"cannot reach the server ({e.reason})"
            except (json.JSONDecodeError, UnicodeDecodeError):
                last = "the server did not answer with JSON"
            except (ConnectionError, OSError) as e:
                last = f"connection failed ({e})"
        raise BackendError(f"{self.name}: {last} after {self.retries + 1} attempts; check that the server runs "
                           f"(--timeout raises the limit)")

    def _one(self, messages: Messages, cfg: GenConfig) -> Generation:
        payload = {"model": self.model, "messages": messages, "max_tokens": cfg.max_new_tokens,
                   "temperature": cfg.temperature, "top_p": cfg.top_p, "seed": cfg.seed}
        t = time.perf_counter()
        r = self._post(payload)
        dt = time.perf_counter() - t
        try:
            choice = r["choices"][0]
            text = choice["message"]["content"] or ""
        except (KeyError, IndexError, TypeError):
            raise BackendError(f"{self.name}: the answer has no choices[0].message.content") from None
        usage = r.get("usage") or {}
        return Generation(text, int(usage.get("prompt_tokens", 0)), int(usage.get("completion_tokens", 0)), dt,
                          choice.get("finish_reason") or "stop")

    def generate(self, batch: Sequence[Messages], cfg: GenConfig) -> list[Generation]:
        """One Generation per conversation; a batch is sent as up to ``concurrency`` requests at once."""
        if len(batch) <= 1 or self.concurrency <= 1:
            return [self._one(m, cfg) for m in batch]
        with ThreadPoolExecutor(min(self.concurrency, len(batch))) as ex:
            return list(ex.map(lambda m: self._one(m, cfg), batch))

    def close(self) -> None:
        pass
