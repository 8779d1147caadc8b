"""The one kind of error a command reports as a single line, without a traceback."""

from __future__ import annotations


class UserError(Exception):
    """Something the user can fix (an argument, an endpoint, a file): the CLI prints
    ``home-emergency: error: <message>`` and exits with ``code``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code
