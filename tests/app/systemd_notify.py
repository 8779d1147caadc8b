"""A stand-in for systemd's notify socket: what a service says with ``sd_notify``."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path


class NotifySocket:
    """What systemd receives from ``sd_notify``: every datagram, in order."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.messages: list[str] = []
        self._cond = threading.Condition()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(str(path))
        self._sock.settimeout(0.2)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            with self._cond:
                self.messages.extend(data.decode().splitlines())
                self._cond.notify_all()

    def wait_for(self, pred: Callable[[str], bool], timeout_s: float) -> str | None:
        end = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for m in self.messages:
                    if pred(m):
                        return m
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def statuses(self) -> list[str]:
        with self._cond:
            return [m.removeprefix("STATUS=") for m in self.messages if m.startswith("STATUS=")]

    def close(self) -> None:
        self._stop.set()
        self._sock.close()
        self._thread.join(timeout=2.0)

    def count(self, message: str) -> int:
        """How often ``message`` came (e.g. ``WATCHDOG=1``)."""
        with self._cond:
            return self.messages.count(message)
