"""The bounded reader every file loader uses: each bad input is one short line."""

from __future__ import annotations

from pathlib import Path

import pytest

from interfaces.documents import parse_json, parse_yaml, read_text
from interfaces.validation import DocumentError, excerpt

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{n}: &{n} [{', '.join(['*' + p] * 9)}]\n" for p, n in zip("abcdefgh", "bcdefghi", strict=True)
)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (BOMB, "expands to more than 200000 values"),
        ("[" * 50_000, "nested deeper than 64 levels"),
        ("a: " + "9" * 5001, "out of range"),
        ("a: " + "9" * 401, "number with more than 100 digits at a"),
        ("a: [1, 2\n", "not valid YAML (line 2, column 1)"),
        ("a: \x16\n", "not valid YAML"),
        ("!!python/object:os.system x", "not valid YAML"),
    ],
)
def test_bad_yaml_is_one_short_line(text: str, expected: str) -> None:
    with pytest.raises(DocumentError) as err:
        parse_yaml(text, "robot.yaml")
    line = str(err.value)
    assert line.startswith("robot.yaml: ") and expected in line
    assert "\n" not in line and len(line) < 200


def test_a_bomb_is_measured_not_expanded() -> None:
    assert len(BOMB) < 400  # 9**9 values in a few hundred bytes


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        (b"[" * 50_000, "nested too deeply"),
        (b"[" + b"9" * 401 + b"]", "number with more than 100 digits at [0]"),
        (b"[" + b"9" * 5001 + b"]", "not valid JSON (line 1, column 4303: number out of range)"),
        (b'{"a": NaN}', "not valid JSON"),
        (b'{"a": 1', "not valid JSON (line 1, column 7: EOF while parsing an object)"),
    ],
)
def test_bad_json_is_one_short_line(data: bytes, expected: str) -> None:
    with pytest.raises(DocumentError) as err:
        parse_json(data, "home.json")
    assert str(err.value) == f"home.json: {expected}" or expected in str(err.value)


def test_reading_bounds_size_and_encoding(tmp_path: Path) -> None:
    path = tmp_path / "f.json"
    path.write_bytes(b'{"name": "\xff"}')
    with pytest.raises(DocumentError, match=r"f.json: not UTF-8 text \(byte 10\)"):
        read_text(path, 1000)
    path.write_bytes(b" " * 2000)
    with pytest.raises(DocumentError, match="larger than"):
        read_text(path, 1000)
    with pytest.raises(DocumentError, match="cannot read scene file"):
        read_text(tmp_path / "missing.json", 1000, "scene file")


def test_excerpts_are_bounded_whatever_the_value() -> None:
    assert excerpt(10**5000).startswith("<integer of about 5001 digits")
    assert len(excerpt("x" * 10**6)) <= 40
    nested: list[object] = []
    for _ in range(10_000):
        nested = [nested, nested]
    assert len(excerpt(nested)) <= 40
    assert "\n" not in excerpt("a\nb")
