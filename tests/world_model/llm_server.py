"""A scripted OpenAI-compatible chat server on 127.0.0.1 for hermetic LLM tests.

Each request's user message is matched against the script (first rule whose
``match`` substring occurs in it); the rule says how to answer: with text, slowly,
with an HTTP error, or with a body that is not valid JSON. Requests are recorded
so a test can assert what was (or was not) asked.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Literal


@dataclass(frozen=True)
class Rule:
    match: str  # substring of the user message; "" matches everything
    kind: Literal["answer", "slow", "error", "malformed"] = "answer"
    text: str = ""
    delay_s: float = 0.0
    status: int = 500


class ScriptedLlmServer:
    """``with ScriptedLlmServer([Rule("stove", text="0.8")]) as srv: srv.url``."""

    def __init__(self, rules: list[Rule]) -> None:
        self.rules = list(rules)
        self.requests: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
                length = int(self.headers.get("Content-Length", "0"))
                try:
                    body = json.loads(self.rfile.read(length).decode("utf-8"))
                    prompt = str(body["messages"][-1]["content"])
                except (ValueError, KeyError, IndexError, TypeError):
                    self._send(400, b'{"error": "bad request"}')
                    return
                with server._lock:
                    server.requests.append({"path": self.path, "body": body})
                rule = next((r for r in server.rules if r.match in prompt), None)
                if self.path != "/v1/chat/completions" or rule is None:
                    self._send(404, b'{"error": "no rule"}')
                    return
                if rule.kind == "error":
                    self._send(rule.status, b'{"error": "scripted failure"}')
                    return
                if rule.kind == "malformed":
                    self._send(200, b'{"choices": [ {"message": ')
                    return
                if rule.kind == "slow" and server._stop.wait(rule.delay_s):
                    return  # shutting down
                reply = {
                    "id": "scripted",
                    "object": "chat.completion",
                    "model": body.get("model", ""),
                    "choices": [
                        {
                            "index": 0,
                            "message": {"role": "assistant", "content": rule.text},
                            "finish_reason": "stop",
                        }
                    ],
                }
                self._send(200, json.dumps(reply).encode("utf-8"))

            def _send(self, status: int, payload: bytes) -> None:
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(payload)))
                    self.end_headers()
                    self.wfile.write(payload)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a timeout test)

            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
                pass

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        return f"http://{host!s}:{port}"

    def prompts(self) -> list[str]:
        with self._lock:
            return [str(r["body"]["messages"][-1]["content"]) for r in self.requests]

    def __enter__(self) -> ScriptedLlmServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)
