"""A scripted OpenAI-compatible chat-completions server on 127.0.0.1 for VLM client tests.

Each request takes the next :class:`Behaviour` from the script (the last one
repeats): answer with a text, answer slowly, fail with an HTTP status, send
malformed JSON, or drop the connection. Requests are recorded for assertions.
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Literal


@dataclass(frozen=True)
class Behaviour:
    kind: Literal["answer", "slow", "status", "malformed", "drop"] = "answer"
    text: str = "No. The room is empty and nothing is burning."
    delay_s: float = 0.0
    status: int = 500


def unused_port() -> int:
    """A loopback port nothing listens on (for 'connection refused')."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


class ScriptedVlmServer:
    def __init__(
        self, *script: Behaviour, responder: Callable[[], Behaviour] | None = None
    ) -> None:
        # ``responder`` (instead of the script) decides each answer when the request comes,
        # e.g. from where the robot is at that moment.
        self.responder = responder
        self.script = list(script) or [Behaviour()]
        self.requests: list[dict[str, Any]] = []
        self.paths: list[str] = []
        self.headers: list[dict[str, str]] = []
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._server = ThreadingHTTPServer(("127.0.0.1", 0), self._handler_class())
        self._server.daemon_threads = True
        self._thread = threading.Thread(
            target=self._server.serve_forever, args=(0.05,), daemon=True
        )

    @property
    def base_url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host!s}:{port}"

    def __enter__(self) -> ScriptedVlmServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._closing.set()  # releases handlers still "thinking"
        self._server.shutdown()
        self._server.server_close()

    def _next(self) -> Behaviour:
        if self.responder is not None:
            return self.responder()
        with self._lock:
            return self.script.pop(0) if len(self.script) > 1 else self.script[0]

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:
                return

            def do_GET(self) -> None:
                # What a health probe asks (``GET /v1/models``), as llama.cpp and vLLM serve it.
                if self.path.rstrip("/") == "/v1/models":
                    self._send(200, b'{"object": "list", "data": [{"id": "scripted"}]}')
                else:
                    self._send(404, b'{"error": "not found"}')

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", "0"))
                body = self.rfile.read(length)
                with owner._lock:
                    owner.paths.append(self.path)
                    owner.headers.append(dict(self.headers.items()))
                    owner.requests.append(json.loads(body))
                b = owner._next()
                if self.path != "/v1/chat/completions":
                    self._send(404, b'{"error": "not found"}')
                    return
                if b.kind == "slow":
                    owner._closing.wait(b.delay_s)  # the model thinking, not test sync
                if b.kind == "status":
                    self._send(b.status, b'{"error": {"message": "scripted failure"}}')
                elif b.kind == "malformed":
                    self._send(200, b'{"choices": [{"message": {"content": "Yes, a fi')
                elif b.kind == "drop":
                    self.close_connection = True
                    self.connection.shutdown(socket.SHUT_RDWR)
                else:
                    reply = {
                        "id": "chatcmpl-test",
                        "object": "chat.completion",
                        "model": owner.requests[-1].get("model", ""),
                        "choices": [
                            {
                                "index": 0,
                                "finish_reason": "stop",
                                "message": {"role": "assistant", "content": b.text},
                            }
                        ],
                    }
                    self._send(200, json.dumps(reply).encode())

            def _send(self, code: int, data: bytes) -> None:
                try:
                    self.send_response(code)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timed out) first

        return Handler
