"""A scripted model API server on 127.0.0.1, for testing the API backends through their real
client libraries.

It speaks two wire protocols: OpenAI chat completions (``POST .../chat/completions``) and the
Gemini API (``POST /v1beta/models/<model>:generateContent``). Each request's sample is found by a
``[sample:<id>]`` marker in its text, and a per-sample script says what that sample's successive
attempts get: a normal answer, or a fault (``429`` with Retry-After, ``503``, a dropped
connection, a stall longer than the client's time out, a 200 without an answer (no choices or
candidates; for OpenAI also a choice without its message), a 200 whose JSON is cut off, a 401
that echoes the key the client sent, a 400, a 404 that quotes the path asked for, a 200 whose
answer text is not a string, a 200 whose usage block is given: ``usage:<JSON>``). Everything the server saw is recorded (arrival and
departure times, attempt numbers, concurrent requests in flight, image parts) so tests can check
the client side behaved: one answer per request, retries counted, Retry-After waited out,
concurrency bounded.

The server is bounded: it answers at most ``max_requests`` requests (then 500s), and its handler
threads are daemons, so a confused client cannot hang the test session.
"""

from __future__ import annotations

import base64
import io
import json
import re
import socket
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from PIL import Image

SAMPLE_RE = re.compile(r"\[sample:([^\]]+)\]")


@dataclass
class Arrival:
    """One request as the server saw it."""

    sample: str
    attempt: int  # 1-based, per sample
    start: float
    end: float = 0.0
    outcome: str = ""
    path: str = ""
    headers: dict[str, str] = field(default_factory=dict)
    images: list[tuple[str, tuple[int, int]]] = field(default_factory=list)  # (mime, size)
    videos: list[str] = field(default_factory=list)  # mime or URL scheme of video parts
    body: dict[str, Any] = field(default_factory=dict)
    raw: bytes = b""  # the body as it came over the wire


class ScriptedServer:
    """See the module docstring. ``faults[sample]`` lists the faults of attempts 1, 2, ..."""

    def __init__(
        self,
        protocol: str = "openai",
        *,
        faults: dict[str, list[str]] | None = None,
        retry_after: str = "1",
        delay_s: float = 0.0,
        stall_s: float = 2.0,
        reasoning_field: bool = False,
        max_requests: int = 300,
        expected_key: str | None = None,
        port: int = 0,
    ) -> None:
        self.protocol = protocol
        self.faults = faults or {}
        self.retry_after = retry_after
        self.delay_s = delay_s
        self.stall_s = stall_s
        self.reasoning_field = reasoning_field
        self.max_requests = max_requests
        self.expected_key = expected_key
        self.arrivals: list[Arrival] = []
        self.inflight = 0
        self.max_inflight = 0
        self._attempts: dict[str, int] = defaultdict(int)
        self._lock = threading.Lock()
        # ``port``: a given one, for a server that comes up where a client already knocked.
        self._httpd = ThreadingHTTPServer(("127.0.0.1", port), self._handler_class())
        self._httpd.daemon_threads = True
        # A short poll interval keeps shutdown() (which waits for one poll) quick.
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def base_url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}" + ("/v1" if self.protocol == "openai" else "")

    def start(self) -> ScriptedServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)

    def by_sample(self) -> dict[str, list[Arrival]]:
        out: dict[str, list[Arrival]] = defaultdict(list)
        with self._lock:
            for arrival in self.arrivals:
                out[arrival.sample].append(arrival)
        return out

    # -- the handler --------------------------------------------------------------------------

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
                pass  # keep pytest output clean

            def do_POST(self) -> None:  # noqa: N802 - http.server API
                server._handle(self)

        return Handler

    def _handle(self, h: BaseHTTPRequestHandler) -> None:
        length = int(h.headers.get("Content-Length", "0"))
        raw = h.rfile.read(length)
        body = json.loads(raw or b"{}")
        text = json.dumps(body)
        match = SAMPLE_RE.search(text)
        sample = match.group(1) if match else "?"
        with self._lock:
            self._attempts[sample] += 1
            attempt = self._attempts[sample]
            arrival = Arrival(
                sample=sample,
                attempt=attempt,
                start=time.monotonic(),
                path=h.path,
                headers={k.lower(): v for k, v in h.headers.items()},
                body=body,
                raw=raw,
            )
            self.arrivals.append(arrival)
            over_budget = len(self.arrivals) > self.max_requests
            self.inflight += 1
            self.max_inflight = max(self.max_inflight, self.inflight)
        try:
            self._collect_media(arrival, body)
            script = self.faults.get(sample, [])
            fault = script[attempt - 1] if attempt <= len(script) else ""
            if over_budget:
                fault = "budget"
            if self.expected_key and not fault and not self._key_ok(arrival):
                fault = "401"
            self._respond(h, arrival, fault)
        finally:
            with self._lock:
                self.inflight -= 1
                arrival.end = time.monotonic()

    def _key_ok(self, arrival: Arrival) -> bool:
        if self.protocol == "openai":
            return arrival.headers.get("authorization") == f"Bearer {self.expected_key}"
        return arrival.headers.get("x-goog-api-key") == self.expected_key

    def _collect_media(self, arrival: Arrival, body: dict[str, Any]) -> None:
        def image(mime: str, b64: str) -> None:
            # google-genai sends URL-safe base64; OpenAI data URLs use the standard alphabet.
            raw = base64.urlsafe_b64decode(b64.replace("+", "-").replace("/", "_") + "==")
            with Image.open(io.BytesIO(raw)) as img:
                arrival.images.append((mime, img.size))

        if self.protocol == "openai":
            for message in body.get("messages", []):
                content = message.get("content")
                for part in content if isinstance(content, list) else []:
                    if part.get("type") == "image_url":
                        url = part["image_url"]["url"]
                        head, _, b64 = url.partition(",")
                        image(head[len("data:") :].split(";")[0], b64)
                    elif part.get("type") == "video_url":
                        url = part["video_url"]["url"]
                        arrival.videos.append(url.split(";")[0] if url.startswith("data:") else url)
        else:
            for content in body.get("contents", []):
                for part in content.get("parts", []):
                    blob = part.get("inlineData") or part.get("inline_data")
                    if blob:
                        mime = blob.get("mimeType") or blob.get("mime_type")
                        if mime.startswith("image/"):
                            image(mime, blob["data"])
                        else:
                            arrival.videos.append(mime)

    def _respond(self, h: BaseHTTPRequestHandler, arrival: Arrival, fault: str) -> None:
        arrival.outcome = fault or "ok"
        if fault == "drop":
            # Close without a byte of response: the client sees a dropped connection.
            h.close_connection = True
            try:
                h.connection.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            return
        if fault == "stall":
            time.sleep(self.stall_s)
            fault = ""
        if fault == "429":
            self._error(h, 429, "rate limited", {"Retry-After": self.retry_after})
        elif fault == "503":
            self._error(h, 503, "overloaded")
        elif fault == "budget":
            self._error(h, 500, "request budget of the test server exhausted")
        elif fault == "empty":
            # A 200 without an answer in it (no choices / no candidates).
            empty = {"choices": []} if self.protocol == "openai" else {"candidates": []}
            self._send(h, 200, {**self._answer(arrival), **empty})
        elif fault == "nomessage" and self.protocol == "openai":
            # A choice without its message (a broken OpenAI-compatible server).
            self._send(h, 200, {**self._answer(arrival), "choices": [{"index": 0}]})
        elif fault == "badjson":
            # A 200 that claims JSON but holds a cut-off document (a misbehaving proxy).
            self._send(h, 200, None, raw=b'{"choices": [{"index": 0, "mess')
        elif fault == "400":
            self._error(h, 400, "bad request")
        elif fault == "404echo":
            # Like real servers' "not found" pages, quote the path asked for (query included).
            self._error(h, 404, f"no route for POST {h.path}")
        elif fault == "badcontent":
            # A 200 whose answer text is not a string (a list; a broken proxy or server).
            answer = self._answer(arrival)
            if self.protocol == "openai":
                answer["choices"][0]["message"]["content"] = [{"weird": 1}]
            else:
                answer["candidates"][0]["content"]["parts"] = [{"text": ["not", "a", "string"]}]
            self._send(h, 200, answer)
        elif fault.startswith("usage:"):
            # A 200 whose usage block is what the script says (a server that miscounts).
            answer = self._answer(arrival)
            answer["usage" if self.protocol == "openai" else "usageMetadata"] = json.loads(
                fault[len("usage:") :]
            )
            self._send(h, 200, answer)
        elif fault == "401":
            # Like real APIs, echo (part of) what was sent: the backend must redact it.
            sent = arrival.headers.get("authorization") or arrival.headers.get("x-goog-api-key")
            self._error(h, 401, f"Incorrect API key provided: {sent}")
        else:
            if self.delay_s:
                time.sleep(self.delay_s)
            self._send(h, 200, self._answer(arrival))

    def _answer(self, arrival: Arrival) -> dict[str, Any]:
        sample = arrival.sample
        thought = f"looking at {len(arrival.images)} images of {sample}"
        answer = f"ANSWER {sample}"
        if self.protocol == "openai":
            message: dict[str, Any] = {"role": "assistant"}
            if self.reasoning_field:
                message["content"] = answer
                message["reasoning_content"] = thought
            else:
                message["content"] = f"<think>{thought}</think>{answer}"
            return {
                "id": f"cmpl-{sample}-{arrival.attempt}",
                "object": "chat.completion",
                "created": int(time.time()),
                "model": arrival.body.get("model", "?"),
                "choices": [{"index": 0, "message": message, "finish_reason": "stop"}],
                "usage": {"prompt_tokens": 11, "completion_tokens": 7, "total_tokens": 18},
            }
        return {
            "candidates": [
                {
                    "content": {
                        "role": "model",
                        "parts": [{"text": thought, "thought": True}, {"text": answer}],
                    },
                    "finishReason": "STOP",
                    "index": 0,
                }
            ],
            "usageMetadata": {
                "promptTokenCount": 13,
                "candidatesTokenCount": 5,
                "thoughtsTokenCount": 4,
                "totalTokenCount": 22,
            },
            "modelVersion": "fake",
        }

    def _error(
        self,
        h: BaseHTTPRequestHandler,
        status: int,
        message: str,
        headers: dict[str, str] | None = None,
    ) -> None:
        if self.protocol == "openai":
            payload = {"error": {"message": message, "type": "test", "code": status}}
        else:
            payload = {"error": {"code": status, "message": message, "status": "TEST"}}
        self._send(h, status, payload, headers)

    @staticmethod
    def _send(
        h: BaseHTTPRequestHandler,
        status: int,
        payload: dict[str, Any] | None,
        headers: dict[str, str] | None = None,
        raw: bytes | None = None,
    ) -> None:
        data = raw if raw is not None else json.dumps(payload).encode()
        try:
            h.send_response(status)
            h.send_header("Content-Type", "application/json")
            h.send_header("Content-Length", str(len(data)))
            for key, value in (headers or {}).items():
                h.send_header(key, value)
            h.end_headers()
            h.wfile.write(data)
        except (BrokenPipeError, ConnectionResetError):
            pass  # the client gave up (its time out): nothing to deliver


@contextmanager
def serving(protocol: str = "openai", **kwargs: Any) -> Iterator[ScriptedServer]:
    """Run a :class:`ScriptedServer` for the duration of a ``with`` block."""
    server = ScriptedServer(protocol, **kwargs).start()
    try:
        yield server
    finally:
        server.stop()
