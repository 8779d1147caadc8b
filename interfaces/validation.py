"""One validation library for every document: pydantic models, one-line errors.

Every document the project reads (Zenoh payloads, the robot config, scene, episode
and P-DSG files) is a pydantic model that forbids unknown keys. :func:`validate`
turns pydantic's error list into one line naming the source, the path to the bad
value and what was expected, quoting at most a short excerpt of the value.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

import pydantic

M = TypeVar("M", bound=pydantic.BaseModel)

EXCERPT_CHARS = 40


class DocumentError(ValueError):
    """A document failed validation; the message is one line for a user."""


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A short, single-line ``repr`` of ``value`` for an error message (or a log line).

    Long text is cut before ``repr`` so a 10 MB value costs no more than a short one;
    ``repr`` escapes newlines and control characters, so the excerpt cannot forge a line.
    """
    if isinstance(value, str | bytes | bytearray) and len(value) > limit:
        value = value[:limit]
    text = repr(value)
    text = text.replace("\n", "\\n").replace("\r", "\\r")
    return text if len(text) <= limit else text[: limit - 1] + "…"


# Control characters and Unicode line breaks, escaped so text cannot start a log line.
_ESCAPES = {i: f"\\x{i:02x}" for i in (*range(32), 127, 0x85)} | {
    ord("\n"): "\\n",
    ord("\r"): "\\r",
    ord("\t"): "\\t",
    0x2028: "\\u2028",
    0x2029: "\\u2029",
}


def clip(text: str, limit: int = 200) -> str:
    """``text`` on one line (control characters escaped), at most about ``limit`` characters.

    For untrusted text that goes into a message or a log line: a key expression or a
    value read off the wire.
    """
    if len(text) > limit:
        text = text[: limit - 1] + "…"
    return text.translate(_ESCAPES)


def error_line(exc: pydantic.ValidationError, source: str) -> str:
    """The first error of ``exc`` as ``source: path.to.key: message (got ...)``."""
    err = exc.errors(include_url=False)[0]
    loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif err["type"] == "missing":
        msg = "required key missing"
    got = f" (got {excerpt(err['input'])})" if err["type"] not in ("missing",) else ""
    more = len(exc.errors()) - 1
    tail = f" [+{more} more]" if more > 0 else ""
    return f"{source}: {loc}: {msg}{got}{tail}"


def validate(model: type[M], doc: Mapping[str, Any] | Any, source: str) -> M:
    """``doc`` as ``model``, or :class:`DocumentError` with one line naming the bad key."""
    try:
        return model.model_validate(doc)
    except pydantic.ValidationError as exc:
        raise DocumentError(error_line(exc, source)) from None


class Document(pydantic.BaseModel):
    """Base of every document model: unknown keys rejected, NaN/inf rejected, immutable."""

    model_config = pydantic.ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
