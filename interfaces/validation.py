"""One validation library for every document: pydantic models, one-line errors.

Every document the project reads (Zenoh payloads, the robot config, scene, episode
and P-DSG files) is a pydantic model that forbids unknown keys. :func:`validate`
turns pydantic's error list into one line naming the source, the path to the bad
value and what was expected, quoting at most a short excerpt of the value::

    robot.yaml: tree.tick_hz: expected > 0, got -1.0
    robot.yaml: tree.leg_stepz: unknown key (expected one of: confirm_turn_deg, ...)
"""

from __future__ import annotations

import contextlib
import reprlib
import types
import typing
from collections.abc import Mapping
from typing import Annotated, Any, TypeVar

import annotated_types
import pydantic
from pydantic.fields import FieldInfo

M = TypeVar("M", bound=pydantic.BaseModel)

EXCERPT_CHARS = 40
# Keys quoted in a path are cut as values are: a 10 MB key must not make a 10 MB line.
KEY_CHARS = 40

# Strict scalars for documents: ``true`` is not the integer 1, ``"12"`` is not 12, and a
# number is not a string. Containers stay lax so a JSON/YAML list fills a tuple field.
StrictInt = Annotated[int, pydantic.Strict()]
StrictFloat = Annotated[float, pydantic.Strict()]
StrictBool = Annotated[bool, pydantic.Strict()]
StrictStr = Annotated[str, pydantic.Strict()]


class DocumentError(ValueError):
    """A document failed validation; the message is one line for a user."""


_repr = reprlib.Repr()
_repr.maxstring = EXCERPT_CHARS
_repr.maxother = EXCERPT_CHARS
_repr.maxlist = _repr.maxtuple = _repr.maxdict = _repr.maxset = 4
_repr.maxlevel = 2


def excerpt(value: Any, limit: int = EXCERPT_CHARS) -> str:
    """A short, single-line ``repr`` of ``value`` for an error message.

    Bounded in time and size whatever the value: containers are cut after a few
    items and levels, and huge integers are described rather than printed (Python
    refuses to print one over 4300 digits).
    """
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 128:
        text = f"<integer of about {int(value.bit_length() * 0.30103) + 1} digits>"
    else:
        try:
            text = _repr.repr(value)
        except ValueError:  # an int deep inside a container, over the digit limit
            text = f"<{type(value).__name__}>"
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


def _key(part: int | str) -> str:
    # Control characters escaped: a key must not start a new line or recolour a terminal.
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(part)[: KEY_CHARS + 1])
    return text if len(text) <= KEY_CHARS else text[: KEY_CHARS - 1] + "…"


def _path(loc: tuple[int | str, ...]) -> str:
    """``('rooms', 2, 'polygons', 0)`` → ``rooms[2].polygons[0]``."""
    out = ""
    for part in loc:
        if part == "[key]":
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + _key(part)
    if len(out) > 4 * KEY_CHARS:  # deep paths keep their ends
        out = out[: 2 * KEY_CHARS] + "…" + out[-2 * KEY_CHARS :]
    return out or "top level"


def _unwrap(tp: Any) -> Any:
    """The type under ``Annotated`` and ``X | None``."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _field_at(
    model: type[pydantic.BaseModel] | None, loc: tuple[int | str, ...]
) -> tuple[FieldInfo | None, Any]:
    """Walk ``loc`` through ``model``'s annotations: (the field's info, its type).

    Best effort, only to phrase an error: ``(None, None)`` where the walk loses its
    way (unions of models, ``Any``).
    """
    current: Any = model
    info: FieldInfo | None = None
    for part in loc:
        current = _unwrap(current)
        if isinstance(current, type) and issubclass(current, pydantic.BaseModel):
            if not isinstance(part, str) or part not in current.model_fields:
                return None, None
            info = current.model_fields[part]
            current = info.annotation
            continue
        origin = typing.get_origin(current)
        args = typing.get_args(current)
        info = None
        if origin in (list, tuple, set, frozenset) and isinstance(part, int) and args:
            if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
                current = args[part] if part < len(args) else None
            else:
                current = args[0]
        elif origin in (dict, Mapping) and args:
            current = args[0] if part == "[key]" else args[1]
        else:
            return None, None
    if info is None and typing.get_origin(current) is Annotated:
        info = FieldInfo.from_annotation(current)  # constraints of an item type
    return info, current


def _num(x: Any) -> str:
    return str(x)  # as the model writes it: ``gt=0`` reads "> 0", ``le=1.0`` "<= 1.0"


def _bounds(info: FieldInfo | None) -> str | None:
    """``0.05–1.0 m`` for a field with a closed range (and a unit), else None."""
    if info is None:
        return None
    extra = info.json_schema_extra
    if isinstance(extra, dict) and "expected" in extra:  # the field's own words
        return str(extra["expected"])
    lo = hi = None
    for m in info.metadata:
        if isinstance(m, annotated_types.Ge | annotated_types.Gt):
            lo = m
        elif isinstance(m, annotated_types.Le | annotated_types.Lt):
            hi = m
    if lo is None or hi is None:
        return None
    unit = f" {extra['unit']}" if isinstance(extra, dict) and "unit" in extra else ""
    low = lo.ge if isinstance(lo, annotated_types.Ge) else lo.gt
    high = hi.le if isinstance(hi, annotated_types.Le) else hi.lt
    if isinstance(lo, annotated_types.Ge) and isinstance(hi, annotated_types.Le):
        return f"{_num(low)}–{_num(high)}{unit}"
    return None  # an open side reads better alone: "> 0"


_EXPECTED = {
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "float_type": "a number",
    "float_parsing": "a number",
    "finite_number": "a finite number",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "string_type": "a string",
    "model_type": "a mapping",
    "model_attributes_type": "a mapping",
    "dict_type": "a mapping",
    "dataclass_type": "a mapping",
    "list_type": "a list",
    "tuple_type": "a list",
    "set_type": "a list",
    "invalid_key": "string keys",
}


def _expectation(err: Any, info: FieldInfo | None) -> str:
    kind, ctx, msg = err["type"], err.get("ctx") or {}, err["msg"]
    if kind in _EXPECTED:
        return f"expected {_EXPECTED[kind]}"
    if kind == "literal_error":
        wanted = str(ctx.get("expected", ""))
        if " or " not in wanted and ", " not in wanted:
            return f"expected {wanted}"
        return "expected one of " + wanted.replace(" or ", ", ")
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        bounds = _bounds(info)
        if bounds is not None:
            return f"expected {bounds}"
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<"}.get(kind, "<=")
        limit = next(iter(ctx.values()), "?")
        wanted = {"greater_than": "gt", "greater_than_equal": "ge", "less_than": "lt"}.get(
            kind, "le"
        )
        for m in info.metadata if info is not None else ():
            if hasattr(m, wanted):
                limit = getattr(m, wanted)  # the bound as written, not as coerced
        return f"expected {op} {_num(limit)}"
    if kind == "too_short":
        n = ctx.get("min_length")
        return "expected at least one item" if n == 1 else f"expected at least {n} items"
    if kind == "too_long":
        return f"expected at most {ctx.get('max_length')} item(s)"
    if kind == "string_too_short":
        n = ctx.get("min_length", 1)
        return "expected a non-empty string" if n == 1 else f"expected at least {n} characters"
    if kind == "string_too_long":
        return f"expected at most {ctx.get('max_length')} characters"
    if kind == "string_pattern_mismatch":
        return f"expected text matching {ctx.get('pattern')}"
    if kind in ("value_error", "assertion_error"):
        text = str(msg)
        for prefix in ("Value error, ", "Assertion failed, "):
            text = text.removeprefix(prefix)
        return text
    return str(msg)[:1].lower() + str(msg)[1:]


def error_line(
    exc: pydantic.ValidationError, source: str, model: type[pydantic.BaseModel] | None = None
) -> str:
    """The first error of ``exc`` as ``source: path.to.key: expected ..., got ...``.

    ``model`` (the validated model) lets the line name the keys an unknown key could
    have been, a field's full range, and show a number as its field's type.
    """
    errors = exc.errors(include_url=False)
    err = errors[0]
    loc = tuple(err["loc"])
    where = _path(loc)
    kind = err["type"]
    more = len(errors) - 1
    tail = f" [+{more} more]" if more > 0 else ""
    if kind == "extra_forbidden":
        target: Any = model
        if loc[:-1]:
            target = _unwrap(_field_at(model, loc[:-1])[1])
        names = (
            sorted(target.model_fields)
            if isinstance(target, type) and issubclass(target, pydantic.BaseModel)
            else []
        )
        hint = f" (expected one of: {', '.join(names)})" if names else ""
        return f"{source}: {where}: unknown key{hint}{tail}"
    if kind == "missing":
        return f"{source}: {where}: required key missing{tail}"
    info, tp = _field_at(model, loc)
    value = err["input"]
    if _unwrap(tp) is float and isinstance(value, int) and not isinstance(value, bool):
        with contextlib.suppress(OverflowError):
            value = float(value)
    expected = _expectation(err, info)
    if not loc and kind == "value_error":  # a whole-document check names its own path
        return f"{source}: {expected}{tail}"
    # A custom message that says what went wrong in its own words needs no "got".
    got = f", got {excerpt(value)}" if expected.startswith("expected") else ""
    return f"{source}: {where}: {expected}{got}{tail}"


def validate(model: type[M], doc: Mapping[str, Any] | Any, source: str) -> M:
    """``doc`` as ``model``, or :class:`DocumentError` with one line naming the bad key."""
    try:
        return model.model_validate(doc)
    except pydantic.ValidationError as exc:
        raise DocumentError(error_line(exc, source, model)) from None
    except RecursionError:
        raise DocumentError(f"{source}: nested too deeply") from None


class Document(pydantic.BaseModel):
    """Base of every document model: unknown keys rejected, NaN/inf rejected, immutable."""

    model_config = pydantic.ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, use_attribute_docstrings=True
    )
