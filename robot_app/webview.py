"""``home-emergency monitor --web``: the monitor's state as a live local web page.

A :class:`http.server.ThreadingHTTPServer` from the standard library serves
one page and its data; the page follows the state through server-sent events
(``/events``: plain HTTP, one JSON document per change, coalesced to at most
ten a second), so neither a web framework nor a websocket library is needed.

It binds loopback by default. The page shows camera images of people in
their homes, so requests whose ``Host`` header is not the address it was
opened on are refused: another web site open in the same browser cannot read
it through a DNS name that points at 127.0.0.1 (DNS rebinding).
"""

from __future__ import annotations

import json
import logging
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from interfaces.grid import decode_grid
from robot_app.monitor_state import MonitorState

log = logging.getLogger(__name__)

_MIN_EVENT_GAP_S = 0.1
_KEEPALIVE_S = 10.0


def page_html() -> bytes:
    return resources.files("robot_app").joinpath("web/index.html").read_bytes()


def map_json(state: MonitorState) -> dict[str, Any] | None:
    """The backend's occupancy and room maps, with room centroids for the labels."""
    info = state.info
    if info is None:
        return None
    grid = decode_grid(
        info.map_origin,
        info.map_resolution,
        info.map_shape,
        info.occupancy_b64,
        info.room_index_b64,
        info.room_ids,
    )
    centroids: dict[str, list[float]] = {}
    for i, room in enumerate(grid.room_ids):
        rows, cols = np.nonzero(grid.room_index == i)
        if rows.size:
            centroids[room] = [
                round(grid.origin[0] + (float(cols.mean()) + 0.5) * grid.resolution, 3),
                round(grid.origin[1] + (float(rows.mean()) + 0.5) * grid.resolution, 3),
            ]
    return {
        "origin": list(info.map_origin),
        "resolution": info.map_resolution,
        "rows": info.map_shape[0],
        "cols": info.map_shape[1],
        "occupancy_b64": info.occupancy_b64,
        "room_index_b64": info.room_index_b64,
        "room_ids": list(info.room_ids),
        "room_types": list(info.room_types),
        "centroids": centroids,
    }


class _Handler(BaseHTTPRequestHandler):
    server: WebServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (stdlib's name)
        log.debug("web: " + format, *args)

    def _send(self, status: int, body: bytes, content_type: str, cache: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "max-age=3600" if cache else "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, doc: Any) -> None:
        self._send(HTTPStatus.OK, json.dumps(doc).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 (stdlib's name)
        if not self.server.host_allowed(self.headers.get("Host", "")):
            self._send(HTTPStatus.FORBIDDEN, b"unexpected Host header\n", "text/plain")
            return
        path = urlsplit(self.path).path
        state = self.server.state
        if path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, page_html(), "text/html; charset=utf-8")
        elif path == "/state.json":
            self._json(state.to_json())
        elif path == "/map.json":
            doc = map_json(state)
            if doc is None:
                self._send(HTTPStatus.NOT_FOUND, b"no map yet\n", "text/plain")
            else:
                self._json(doc)
        elif path.startswith("/alert/") and path.endswith(".jpg"):
            jpeg = state.alert_image(path[len("/alert/") : -len(".jpg")])
            if jpeg:
                self._send(HTTPStatus.OK, jpeg, "image/jpeg", cache=True)
            else:
                self._send(HTTPStatus.NOT_FOUND, b"no such image\n", "text/plain")
        elif path == "/events":
            self._events()
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")

    def _events(self) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        state = self.server.state
        seen = -1
        try:
            while not self.server.stopping.is_set():
                version = state.wait_change(seen, _KEEPALIVE_S)
                if version == seen:
                    self.wfile.write(b": keep-alive\n\n")
                else:
                    seen = version
                    data = json.dumps(state.to_json())
                    self.wfile.write(f"data: {data}\n\n".encode())
                self.wfile.flush()
                # Coalesce bursts (a simulated robot publishes hundreds of poses a second).
                self.server.stopping.wait(_MIN_EVENT_GAP_S)
        except (BrokenPipeError, ConnectionResetError):
            pass
        self.close_connection = True


class WebServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, state: MonitorState, host: str = "127.0.0.1", port: int = 8765) -> None:
        super().__init__((host, port), _Handler)
        self.state = state
        self.stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        host = str(host)
        return f"http://{'[' + host + ']' if ':' in host else host}:{port}/"

    def host_allowed(self, header: str) -> bool:
        bound = str(self.server_address[0]).lower()
        if bound in ("0.0.0.0", "::"):
            return True  # opened to the network on purpose (--web 0.0.0.0:PORT)
        try:
            parts = urlsplit("//" + header)
            name, port = (parts.hostname or "").lower(), parts.port
        except ValueError:
            return False
        if port is not None and port != self.server_address[1]:
            return False
        return name in {bound, "localhost", "127.0.0.1", "::1"}

    def start(self) -> str:
        self._thread = threading.Thread(target=self.serve_forever, name="web-view", daemon=True)
        self._thread.start()
        return self.url

    def close(self) -> None:
        self.stopping.set()
        self.state.wake()  # the event streams see `stopping` and end now
        self.shutdown()
        self.server_close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
