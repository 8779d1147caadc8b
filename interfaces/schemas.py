"""JSON Schemas of every Zenoh payload, for clients written without this code.

``home-emergency schemas --out docs/schemas`` writes one file per payload type
(``pose-v1.json``, ``skill_goal-v1-navigate.json`` …); a test checks that the
committed files match the message models, so the docs cannot drift from the wire.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from interfaces.messages import Message, payload_types

DIALECT = "https://json-schema.org/draft/2020-12/schema"
# The file formats' schemas share the folder (``home-emergency config schemas``): not ours.
FILE_FORMAT_PREFIX = "file-"


def _ours(out: Path) -> list[Path]:
    return [p for p in out.glob("*.json") if not p.name.startswith(FILE_FORMAT_PREFIX)]


def file_name(cls: type[Message]) -> str:
    """``pose/1`` → ``pose-v1.json``; an envelope adds its content: ``skill_goal-v1-navigate``."""
    name, _, version = cls.SCHEMA.partition("/")
    stem = f"{name}-v{version}"
    for arg in cls.__pydantic_generic_metadata__["args"]:
        if isinstance(arg, type) and issubclass(arg, Message):
            stem += "-" + arg.SCHEMA.partition("/")[0].rsplit("_", 1)[0]
    return stem + ".json"


def schema_document(cls: type[Message]) -> dict[str, Any]:
    doc = cls.model_json_schema(by_alias=True, mode="validation")
    origin = cls.__pydantic_generic_metadata__["origin"] or cls
    doc.setdefault("description", " ".join((origin.__doc__ or cls.SCHEMA).split()))
    return {"$schema": DIALECT, "$id": file_name(cls), "x-schema": cls.SCHEMA} | doc


def documents() -> dict[str, str]:
    """File name → JSON text, for every payload type."""
    return {
        file_name(cls): json.dumps(schema_document(cls), indent=2, sort_keys=False) + "\n"
        for cls in payload_types()
    }


def write(out: Path) -> list[Path]:
    """Write every schema to ``out`` (stale payload schemas there are removed; the file
    formats' ``file-*.json`` are left alone)."""
    out.mkdir(parents=True, exist_ok=True)
    docs = documents()
    for old in _ours(out):
        if old.name not in docs:
            old.unlink()
    paths = []
    for name, text in docs.items():
        path = out / name
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths


def stale(out: Path) -> list[str]:
    """Names of the files in ``out`` that are missing, differ, or should not be there."""
    docs = documents()
    bad = [
        name
        for name, text in docs.items()
        if not (out / name).is_file() or (out / name).read_text(encoding="utf-8") != text
    ]
    bad += [p.name for p in _ours(out) if p.name not in docs]
    return sorted(bad)
