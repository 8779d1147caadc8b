"""Reading document files (YAML, JSON, JSON Lines) with bounds and one-line errors.

Every file loader of the project reads through here, so every one of them turns
bad input into a :class:`~interfaces.validation.DocumentError` with one line
naming the file: a file too large, bytes that are not UTF-8, syntax errors (with
line and column), nesting deeper than :data:`MAX_DEPTH`, numbers too large to be
meant (over :data:`MAX_INT_DIGITS` digits), and YAML aliases that expand into
more than :data:`MAX_YAML_NODES` values (an "alias bomb": 258 bytes can stand for
billions of values). JSON goes through pydantic's parser (jiter, Rust), which
bounds nesting and numbers itself; YAML through PyYAML's safe loader, its node
graph measured before anything is built from it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pydantic_core
import yaml

from interfaces.validation import DocumentError, excerpt

MiB = 1024 * 1024
MAX_DEPTH = 64
MAX_INT_DIGITS = 100
MAX_YAML_NODES = 200_000
MAX_LINE_BYTES = 1 * MiB

# A run of opening brackets deeper than MAX_DEPTH: PyYAML would scan all of it first.
_DEEP_FLOW = re.compile(r"[\[{](?:\s*[\[{]){" + str(MAX_DEPTH) + ",}")
_JIT_POS = re.compile(r"^(?P<msg>.*) at line (?P<line>\d+) column (?P<col>\d+)$")


def read_text(path: str | Path, max_bytes: int, what: str = "file") -> str:
    """The UTF-8 text of ``path``, at most ``max_bytes`` long."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise DocumentError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise DocumentError(f"{path}: {what} larger than {max_bytes // MiB or 1} MiB")
    return decode(data, str(path))


def decode(data: bytes, source: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DocumentError(f"{source}: not UTF-8 text (byte {exc.start})") from None


def parse_json(text: str | bytes, source: str) -> Any:
    """Decode one JSON value; errors give line and column as ``(line L, column C: why)``."""
    try:
        doc = pydantic_core.from_json(text, allow_inf_nan=False)
    except ValueError as exc:
        m = _JIT_POS.match(str(exc))
        if m and "recursion limit" in m["msg"]:
            raise DocumentError(
                f"{source}: nested too deeply (line {m['line']}, column {m['col']})"
            ) from None
        where = f"line {m['line']}, column {m['col']}: {m['msg']}" if m else str(exc)[:80]
        raise DocumentError(f"{source}: not valid JSON ({where})") from None
    _check_tree(doc, source)
    return doc


def iter_json_lines(
    path: str | Path, max_bytes: int, what: str = "file"
) -> Iterator[tuple[int, Any]]:
    """``(line number, decoded value)`` for each non-blank line of a JSON Lines file."""
    text = read_text(path, max_bytes, what)
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if len(line) > MAX_LINE_BYTES:
            raise DocumentError(f"{path}:{n}: line longer than {MAX_LINE_BYTES // MiB} MiB")
        yield n, parse_json(line, f"{path}:{n}")


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader; the node graph is measured before it is built."""


def parse_yaml(text: str, source: str) -> Any:
    """Decode one YAML document with PyYAML's safe loader, bounded."""
    if _DEEP_FLOW.search(text):
        raise DocumentError(f"{source}: nested deeper than {MAX_DEPTH} levels")
    try:
        loader = _BoundedLoader(text)  # the reader checks the characters here
    except yaml.YAMLError as exc:
        raise DocumentError(f"{source}: not valid YAML: {_cut(str(exc).splitlines()[0])}") from None
    try:
        try:
            node = loader.get_single_node()
        except RecursionError:
            raise DocumentError(f"{source}: nested too deeply") from None
        except yaml.YAMLError as exc:
            raise _yaml_error(exc, source) from None
        if node is None:
            return None
        _check_nodes(node, source)
        try:
            doc = loader.construct_document(node)
        except yaml.YAMLError as exc:
            raise _yaml_error(exc, source) from None
        except (ValueError, OverflowError) as exc:  # e.g. an integer over Python's digit limit
            raise DocumentError(f"{source}: a value is out of range ({_cut(str(exc))})") from None
    finally:
        loader.dispose()
    _check_tree(doc, source)
    return doc


def _yaml_error(exc: yaml.YAMLError, source: str) -> DocumentError:
    mark = getattr(exc, "problem_mark", None)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
    problem = getattr(exc, "problem", None) or str(exc)
    return DocumentError(f"{source}: not valid YAML{where}: {_cut(problem)}")


def _cut(text: str, limit: int = 80) -> str:
    """One line of at most ``limit`` characters of a parser's message."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 1] + "…"


def read_yaml(path: str | Path, max_bytes: int = MiB, what: str = "file") -> Any:
    """Read and decode a YAML file (see :func:`parse_yaml`)."""
    return parse_yaml(read_text(path, max_bytes, what), str(path))


def _check_nodes(root: yaml.Node, source: str) -> None:
    """Reject a node graph whose aliases expand past :data:`MAX_YAML_NODES` values.

    The expanded size is counted once per distinct node (memoised), so measuring a
    billion-value bomb costs as little as reading it.
    """
    sizes: dict[int, int] = {}
    depth_of: dict[int, int] = {}
    # Iterative post-order walk: nesting is bounded separately, recursion would not be.
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    depth_of[id(root)] = 1
    while stack:
        node, done = stack.pop()
        if id(node) in sizes and not done:
            continue
        children: list[yaml.Node] = []
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        if not done:
            d = depth_of[id(node)]
            if d > MAX_DEPTH:
                raise DocumentError(f"{source}: nested deeper than {MAX_DEPTH} levels")
            stack.append((node, True))
            for c in children:
                if id(c) not in sizes:
                    depth_of[id(c)] = max(depth_of.get(id(c), 0), d + 1)
                    stack.append((c, False))
            continue
        total = 1 + sum(sizes.get(id(c), 1) for c in children)
        if total > MAX_YAML_NODES:
            raise DocumentError(
                f"{source}: expands to more than {MAX_YAML_NODES} values (YAML aliases?)"
            )
        sizes[id(node)] = total


def _check_tree(doc: Any, source: str) -> None:
    """Reject integers over :data:`MAX_INT_DIGITS` digits and nesting over :data:`MAX_DEPTH`."""
    limit = 10**MAX_INT_DIGITS
    stack: list[tuple[Any, int, str]] = [(doc, 1, "")]
    seen: set[int] = set()
    while stack:
        value, depth, where = stack.pop()
        if isinstance(value, int) and not isinstance(value, bool):
            if not -limit < value < limit:
                at = f" at {where}" if where else ""
                raise DocumentError(f"{source}: number with more than {MAX_INT_DIGITS} digits{at}")
            continue
        if not isinstance(value, dict | list):
            continue
        if depth > MAX_DEPTH:
            raise DocumentError(f"{source}: nested deeper than {MAX_DEPTH} levels")
        if id(value) in seen:  # a YAML alias: already checked
            continue
        seen.add(id(value))
        if isinstance(value, dict):
            for k, v in value.items():
                stack.append((v, depth + 1, _join(where, k)))
        else:
            for i, v in enumerate(value):
                stack.append((v, depth + 1, f"{where}[{i}]"))


def _join(where: str, key: Any) -> str:
    text = excerpt(key, 40) if not isinstance(key, str) else key[:40]
    return f"{where}.{text}" if where else text
