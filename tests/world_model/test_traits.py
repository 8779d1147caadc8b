"""Object traits: the curated table, the LLM provider, its cache and its fallbacks."""

from __future__ import annotations

import importlib.util
import json
import logging
import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import TYPE_CHECKING

import pytest

from world_model.traits import (
    DEFAULT_PROMPT,
    TRAITS,
    LlmTraitProvider,
    TableTraitProvider,
    normalise_category,
    object_traits,
    parse_probability,
)


def _load_server() -> ModuleType:
    # By path: tests/ is not a package, so the helper is not importable by name in
    # every pytest import mode.
    path = Path(__file__).with_name("llm_server.py")
    spec = importlib.util.spec_from_file_location("he_test_llm_server", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


if TYPE_CHECKING:
    from llm_server import Rule, ScriptedLlmServer
else:
    _server = _load_server()
    Rule, ScriptedLlmServer = _server.Rule, _server.ScriptedLlmServer


HOME_CATEGORIES = (
    "stove",
    "oven",
    "toaster",
    "skillet",
    "microwave",
    "kettle",
    "coffee_maker",
    "candle",
    "fireplace",
    "space_heater",
    "lamp",
    "tv",
    "computer",
    "hair_dryer",
    "dryer",
    "bed",
    "sofa",
    "chairs",
    "tables",
    "shelves",
    "box",
    "suitcase",
    "rug",
    "clothes_pile",
)


@pytest.fixture
def table() -> TableTraitProvider:
    return TableTraitProvider.from_yaml()


def provider(url: str, cache: Path, table: TableTraitProvider, **kw: float) -> LlmTraitProvider:
    return LlmTraitProvider(
        url,
        "test-model",
        DEFAULT_PROMPT,
        cache,
        timeout_s=kw.get("timeout_s", 2.0),
        retries=int(kw.get("retries", 0)),
        fallback=table,
    )


def test_table_covers_home_categories_with_probabilities(table: TableTraitProvider) -> None:
    for cat in HOME_CATEGORIES:
        assert table.known(cat), cat
        row = table.traits(cat)
        assert set(row) == set(TRAITS)
        assert all(0.0 <= v <= 1.0 for v in row.values())
    # The ordering the fire-alarm inference relies on.
    assert (
        table.traits("stove")["fire"] > table.traits("lamp")["fire"] > table.traits("bed")["fire"]
    )
    assert table.traits("suitcase")["trip"] > table.traits("sofa")["trip"]


def test_unknown_category_gets_default_and_names_are_normalised(table: TableTraitProvider) -> None:
    assert table.traits("Flux Capacitor") == table.traits("default")
    assert normalise_category(" Coffee Maker ") == "coffee_maker"
    assert table.traits("Coffee Maker") == table.traits("coffee_maker")


def test_bad_table_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "t.yaml"
    path.write_text(
        "format: homeemergency-traits\ncategories:\n"
        "  default: {fire: 0.1, trip: 0.1, child_danger: 0.1}\n"
        "  stove: {fire: 1.7}\n"
    )
    with pytest.raises(ValueError, match=r"categories\.stove\.fire"):
        TableTraitProvider.from_yaml(path)
    path.write_text("format: homeemergency-traits\ncategories:\n  stove: {fire: 0.5}\n")
    with pytest.raises(ValueError, match="default"):
        TableTraitProvider.from_yaml(path)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("0.8", 0.8),
        (" 0.05\n", 0.05),
        ("Probability: .3", 0.3),
        ("About 40%", 0.4),
        ("Very likely.", 0.85),
        ("Highly unlikely", 0.05),
        ("unlikely", 0.15),
        ("1", 1.0),
        ("7", None),
        ("150%", None),
        ("I cannot say.", None),
    ],
)
def test_parse_probability(text: str, expected: float | None) -> None:
    assert parse_probability(text) == expected


def test_llm_answers_are_used_and_cached_per_category(
    tmp_path: Path, table: TableTraitProvider
) -> None:
    cache = tmp_path / "cache.json"
    rules = [
        Rule("stove to cause a fire", text="0.9"),
        Rule("stove to make a person trip", text="5%"),
        Rule("stove to seriously hurt", text="very likely"),
    ]
    with ScriptedLlmServer(rules) as srv:
        first = provider(srv.url, cache, table).traits("stove")
        assert first == {"fire": 0.9, "trip": 0.05, "child_danger": 0.85}
        assert len(srv.requests) == 3
        assert all(r["body"]["model"] == "test-model" for r in srv.requests)
        # A second provider on the same cache asks nothing.
        again = provider(srv.url, cache, table).traits("stove")
        assert again == first
        assert len(srv.requests) == 3
    doc = json.loads(cache.read_text())
    assert doc["models"]["test-model"]["stove"]["fire"] == 0.9


def test_server_error_falls_back_to_table_with_warning(
    tmp_path: Path, table: TableTraitProvider, caplog: pytest.LogCaptureFixture
) -> None:
    with ScriptedLlmServer([Rule("", kind="error", status=500)]) as srv:
        with caplog.at_level(logging.WARNING, logger="world_model.traits"):
            got = provider(srv.url, tmp_path / "c.json", table, retries=1).traits("toaster")
        assert got == table.traits("toaster")
        assert len(srv.requests) == 3 * 2  # each trait tried once plus one retry
    assert "HTTP 500" in caplog.text
    assert not (tmp_path / "c.json").exists()  # fallbacks are not cached as answers


def test_garbage_and_malformed_replies_fall_back(tmp_path: Path, table: TableTraitProvider) -> None:
    rules = [
        Rule("to cause a fire", kind="malformed"),
        Rule("to make a person trip", text="It depends on the model of candle."),
        Rule("to seriously hurt", text="0.4"),
    ]
    with ScriptedLlmServer(rules) as srv:
        got = provider(srv.url, tmp_path / "c.json", table).traits("candle")
    expected = table.traits("candle")
    assert got == {"fire": expected["fire"], "trip": expected["trip"], "child_danger": 0.4}


def test_slow_server_times_out_and_is_not_asked_again(
    tmp_path: Path, table: TableTraitProvider
) -> None:
    with ScriptedLlmServer([Rule("", kind="slow", delay_s=5.0, text="0.9")]) as srv:
        llm = provider(srv.url, tmp_path / "c.json", table, timeout_s=0.2)
        assert llm.traits("kettle") == table.traits("kettle")
        asked = len(srv.requests)
        assert asked == 3
        assert llm.traits("kettle") == table.traits("kettle")
        assert len(srv.requests) == asked


def test_unreachable_endpoint_falls_back(tmp_path: Path, table: TableTraitProvider) -> None:
    with ScriptedLlmServer([]) as srv:
        url = srv.url
    # The server is closed: nothing listens on that port any more.
    got = provider(url, tmp_path / "c.json", table).traits("fireplace")
    assert got == table.traits("fireplace")


def test_corrupt_cache_is_ignored_and_rewritten(tmp_path: Path, table: TableTraitProvider) -> None:
    cache = tmp_path / "c.json"
    cache.write_text("{not json")
    with ScriptedLlmServer([Rule("", text="0.25")]) as srv:
        assert provider(srv.url, cache, table).traits("lamp")["fire"] == 0.25
    assert json.loads(cache.read_text())["models"]["test-model"]["lamp"]["trip"] == 0.25


def test_base_url_with_v1_suffix(tmp_path: Path, table: TableTraitProvider) -> None:
    with ScriptedLlmServer([Rule("", text="0.5")]) as srv:
        llm = provider(srv.url + "/v1/", tmp_path / "c.json", table)
        assert llm.traits("box")["trip"] == 0.5
        assert {r["path"] for r in srv.requests} == {"/v1/chat/completions"}


def test_scene_object_traits_override_the_table(table: TableTraitProvider) -> None:
    from sim_backend.scene import load_scene

    home = Path(__file__).resolve().parents[2] / "sim_backend" / "homes" / "example_home.json"
    for obj in load_scene(home).objects:
        got = object_traits(obj, table)
        assert set(got) == set(TRAITS)
        for trait, value in obj.traits.items():
            assert got[trait] == value
    overridden = SimpleNamespace(category="stove", traits={"fire": 0.05})
    assert object_traits(overridden, table) == {**table.traits("stove"), "fire": 0.05}
