"""Mutated files through the real loaders: one error line each, never a traceback.

1,000 seeded mutations per format (robot config, scene, episode, P-DSG), plus the
trigger and trait tables: byte flips (invalid UTF-8 included), truncation, deep
nesting, huge and non-finite numbers, wrong types, misspelt and unknown keys, and
YAML alias bombs. Every load either succeeds or raises the project's
:class:`~interfaces.validation.DocumentError` with a single short line; a handful of
the worst files also go through the command line, which must exit 2 with one line.
"""

from __future__ import annotations

import copy
import json
import random
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from interfaces.validation import DocumentError
from perception.triggers import TriggerSettings
from robot_app.config import config_dir, load_config
from robot_app.demo import demo_episode
from robot_app.launch import scene_objects
from sim_backend.episode import load_episodes, save_episodes
from sim_backend.raster import rasterize
from sim_backend.scene import Scene, load_scene
from tests.conftest import EXAMPLE_HOME
from world_model.pdsg import SceneGraph
from world_model.places import PlacesGraph
from world_model.traits import TableTraitProvider

N = 1000
# The longest error line any mutation may produce (a 258-byte alias bomb once gave 15 MB).
MAX_LINE = 600

BOMB = "\n".join(
    [
        'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]',
        *(
            f"{n}: &{n} [{', '.join(['*' + p] * 9)}]"
            for p, n in zip("abcdefgh", "bcdefghi", strict=True)
        ),
    ]
)
NASTY_VALUES: list[Any] = [
    None,
    "",
    "a/b",
    "x" * 5000,
    0,
    -1,
    True,
    [],
    {},
    [[[[[]]]]],
    1e308,
    -1e308,
    2**63,
    10**400,
    "NaN",
]
NASTY_NUMBERS = ["1e308", "-1e308", str(2**63), "9" * 401, "9" * 5001, "1e999", "NaN", "-0"]


def _walk(doc: Any) -> list[tuple[Any, Any]]:
    """Every (container, key) pair in a decoded document."""
    out: list[tuple[Any, Any]] = []
    stack = [doc]
    while stack:
        node = stack.pop()
        items = node.items() if isinstance(node, dict) else enumerate(node)
        for k, v in list(items):
            out.append((node, k))
            if isinstance(v, dict | list):
                stack.append(v)
    return out


def _structural(doc: Any, rng: random.Random) -> Any:
    """Change one value or key of a decoded document (types, names, numbers)."""
    pairs = _walk(doc)
    if not pairs:
        return doc
    node, key = rng.choice(pairs)
    how = rng.randrange(5)
    if how == 0:
        node[key] = rng.choice(NASTY_VALUES)
    elif how == 1 and isinstance(node, dict):  # a misspelt key
        node[str(key)[::-1] + "x"] = node.pop(key)
    elif how == 2 and isinstance(node, dict):  # an unknown key
        node["perceptoin"] = 1
    elif how == 3:  # a section given as a string
        node[key] = "on"
    elif isinstance(node, dict):
        del node[key]
    else:
        node[key] = "unknown-name"
    return doc


def _textual(text: str, rng: random.Random, yaml_text: bool) -> bytes:
    """Mutate the file's bytes: flips, truncation, nesting, huge numbers, bombs."""
    data = bytearray(text.encode())
    how = rng.randrange(6 if yaml_text else 5)
    if how == 0:  # byte flips, invalid UTF-8 included
        for _ in range(rng.randint(1, 8)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        return bytes(data)
    if how == 1:
        return bytes(data[: rng.randrange(len(data))])
    if how == 2:  # deep nesting at a random place
        at = rng.randrange(len(data))
        return bytes(data[:at]) + b"[" * rng.choice([100, 1000, 50_000]) + bytes(data[at:])
    if how == 3:  # replace a number with an absurd one
        tokens = text.split(" ")
        spots = [i for i, t in enumerate(tokens) if t[:1].isdigit() or t[:2] == "-1"]
        if spots:
            i = rng.choice(spots)
            tail = "".join(c for c in tokens[i] if c in ",]}\n")
            tokens[i] = rng.choice(NASTY_NUMBERS) + tail
        return " ".join(tokens).encode()
    if how == 4:  # the whole document replaced
        return rng.choice([b"", b"null", b"[]", b'"text"', b"42", b"\xff\xfe\x00"])
    return BOMB.encode()


def _mutants(
    text: str,
    parse: Callable[[str], Any],
    dump: Callable[[Any], str],
    seed: int,
    yaml_text: bool,
    n: int = N,
) -> list[bytes]:
    rng = random.Random(seed)
    base = parse(text)
    out = []
    for _ in range(n):
        if rng.random() < 0.5:
            doc = _structural(copy.deepcopy(base), rng)
            out.append(dump(doc).encode())
        else:
            out.append(_textual(text, rng, yaml_text))
    return out


def _run_all(tmp_path: Path, name: str, mutants: list[bytes], load: Callable[[Path], Any]) -> int:
    """Load every mutant; return how many loaded. Fails on any other exception."""
    path = tmp_path / name
    loaded = 0
    crashes: list[str] = []
    for i, data in enumerate(mutants):
        path.write_bytes(data)
        try:
            load(path)
            loaded += 1
        except DocumentError as exc:
            line = str(exc)
            assert "\n" not in line, f"mutant {i}: more than one line: {line[:200]!r}"
            assert len(line) <= MAX_LINE, f"mutant {i}: a {len(line)}-character line"
        except Exception as exc:  # noqa: BLE001 - any other exception is the failure counted
            crashes.append(f"mutant {i}: {type(exc).__name__}: {str(exc)[:120]}")
    assert not crashes, f"{len(crashes)} tracebacks, e.g. {crashes[:3]}"
    return loaded


@pytest.fixture(scope="module")
def pdsg_text(example_scene: Scene) -> str:
    grid = rasterize(example_scene, 0.05)
    places = PlacesGraph.build(grid, 0.25)
    objects = scene_objects(example_scene, TableTraitProvider.from_yaml())
    room_types = {r.id: r.type for r in example_scene.rooms}
    graph = SceneGraph.build(grid, places, room_types, objects, {"office": 1.0})
    doc = graph.to_json()
    # Every node kind and edge kind, but few of each: the mutations, not the size, matter.
    for layer in ("places", "objects", "intra_edges", "inter_edges"):
        doc[layer] = doc[layer][:12]
    return json.dumps(doc)


def _yaml_dump(doc: Any) -> str:
    return yaml.dump(doc, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), allow_unicode=True)


def test_mutated_robot_configs(tmp_path: Path) -> None:
    text = (config_dir() / "robot.yaml").read_text()
    mutants = _mutants(text, yaml.safe_load, _yaml_dump, seed=1, yaml_text=True)
    loaded = _run_all(tmp_path, "robot.yaml", mutants, load_config)
    assert 0 < loaded < N  # the mutations reach both sides


def _scene_and_maps(path: Path) -> None:
    """A scene that loads must also give maps and places (what `run` does next)."""
    scene = load_scene(path)
    PlacesGraph.build(rasterize(scene, 0.05), 0.25)


def test_mutated_scenes(tmp_path: Path) -> None:
    text = EXAMPLE_HOME.read_text()
    mutants = _mutants(text, json.loads, json.dumps, seed=2, yaml_text=False)
    loaded = _run_all(tmp_path, "home.json", mutants, _scene_and_maps)
    assert 0 < loaded < N


def test_mutated_episodes(tmp_path: Path) -> None:
    src = tmp_path / "src.jsonl"
    save_episodes([demo_episode(True), demo_episode(False)], src)
    text = src.read_text().splitlines()[0]
    mutants = _mutants(text, json.loads, json.dumps, seed=3, yaml_text=False)
    loaded = _run_all(tmp_path, "eps.jsonl", mutants, load_episodes)
    assert 0 < loaded < N


def test_mutated_pdsg_files(tmp_path: Path, pdsg_text: str) -> None:
    mutants = _mutants(pdsg_text, json.loads, json.dumps, seed=4, yaml_text=False)
    loaded = _run_all(tmp_path, "pdsg.json", mutants, SceneGraph.load)
    assert 0 < loaded < N


def test_mutated_trigger_and_trait_tables(tmp_path: Path) -> None:
    from interfaces.documents import read_yaml
    from interfaces.validation import validate
    from perception.triggers import TriggersFile

    def load_triggers(path: Path) -> TriggerSettings:
        return validate(TriggersFile, read_yaml(path), str(path)).triggers

    text = (config_dir() / "triggers.yaml").read_text()
    mutants = _mutants(text, yaml.safe_load, _yaml_dump, seed=5, yaml_text=True, n=300)
    _run_all(tmp_path, "triggers.yaml", mutants, load_triggers)
    text = (config_dir() / "traits.yaml").read_text()
    mutants = _mutants(text, yaml.safe_load, _yaml_dump, seed=6, yaml_text=True, n=300)
    _run_all(tmp_path, "traits.yaml", mutants, TableTraitProvider.from_yaml)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "robot_app.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _one_line_exit_2(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert len(lines) == 1 and len(lines[0]) <= MAX_LINE, lines[:3]
    for needle in needles:
        assert needle in lines[0]


_SLOW = pytest.mark.slow  # one process each: the bomb and the override stay in the fast suite


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (BOMB.encode(), "expands to more than"),
        pytest.param(b"[" * 50_000, "nested deeper than 64 levels", marks=_SLOW),
        pytest.param(b"robot:\n  robot_id: \xff\xfe\n", "not UTF-8", marks=_SLOW),
        pytest.param(b"robot:\n  robot_id: 'a/b'\n", "robot.robot_id", marks=_SLOW),
        pytest.param(b"tree: fast\n", "tree: expected a mapping", marks=_SLOW),
    ],
)
def test_cli_rejects_bad_configs_in_one_line(tmp_path: Path, content: bytes, needle: str) -> None:
    bad = tmp_path / "robot.yaml"
    bad.write_bytes(content)
    _one_line_exit_2(_cli("tree", "--config", str(bad)), needle)


def test_cli_rejects_a_misspelt_override() -> None:
    _one_line_exit_2(_cli("tree", "--set", "perceptoin.x=1"), "--set: perceptoin: unknown key")


def test_cli_rejects_bad_scenes_and_episodes_at_load(tmp_path: Path) -> None:
    """``bench`` reads every episode and scene before it runs one: bad ones stop it at load."""
    scene_doc = json.loads(EXAMPLE_HOME.read_text())
    scene_doc["rooms"][0]["polygons"][0][0] = [1e308, 2**63]
    (tmp_path / "home.json").write_text(json.dumps(scene_doc))
    ep = demo_episode(True).to_json()
    ep["scene"] = "home.json"
    (tmp_path / "eps.jsonl").write_text(json.dumps(ep) + "\n")
    out = tmp_path / "out"
    args = ("bench", "--episodes", str(tmp_path / "eps.jsonl"), "--agents", "random")
    _one_line_exit_2(_cli(*args, "--out", str(out)), "rooms[0].polygons[0][0]")

    ep["audio"]["sound"] = "kazoo"
    (tmp_path / "eps.jsonl").write_text(json.dumps(ep) + "\n")
    _one_line_exit_2(_cli(*args, "--out", str(out)), "audio.sound: unknown sound 'kazoo'")
