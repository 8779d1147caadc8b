"""The config reference and the file formats' JSON Schemas in docs/ match the models.

They are generated (``home-emergency config reference`` / ``config schemas``); a
model change without regenerating fails here. The shipped files validate against
the exported schemas with an independent validator (``jsonschema``), so a third
party can check their own files without this package.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import yaml

from robot_app.config import config_dir
from robot_app.demo import demo_episode
from robot_app.reference import FILE_SCHEMAS, config_reference, file_schema
from tests.conftest import EXAMPLE_HOME, ROOT

DOCS = ROOT / "docs"
REGENERATE = "regenerate with `home-emergency config reference > docs/configuration.md`"


def test_config_reference_is_current() -> None:
    text = (DOCS / "configuration.md").read_text(encoding="utf-8")
    assert text == config_reference(), REGENERATE


@pytest.mark.parametrize("name", sorted(FILE_SCHEMAS))
def test_schema_files_are_current(name: str) -> None:
    path = DOCS / "schemas" / name
    assert json.loads(path.read_text(encoding="utf-8")) == file_schema(FILE_SCHEMAS[name], name), (
        "regenerate with `home-emergency config schemas --out docs/schemas`"
    )


def _schema(name: str) -> dict[str, object]:
    schema: dict[str, object] = json.loads((DOCS / "schemas" / name).read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def test_shipped_files_validate_against_the_exported_schemas(tmp_path: Path) -> None:
    cases = {
        "file-robot-config.json": yaml.safe_load((config_dir() / "robot.yaml").read_text()),
        "file-scene.json": json.loads(EXAMPLE_HOME.read_text()),
        "file-episode.json": json.loads(json.dumps(demo_episode(True).to_json())),
        "file-triggers.json": yaml.safe_load((config_dir() / "triggers.yaml").read_text()),
        "file-traits.json": yaml.safe_load((config_dir() / "traits.yaml").read_text()),
    }
    for name, doc in cases.items():
        jsonschema.validate(doc, _schema(name), cls=jsonschema.Draft202012Validator)


def test_the_schema_rejects_what_the_loader_rejects() -> None:
    scene = json.loads(EXAMPLE_HOME.read_text())
    scene["rooms"][0]["colour"] = "red"  # an unknown key
    with pytest.raises(jsonschema.ValidationError, match="colour"):
        jsonschema.validate(scene, _schema("file-scene.json"))
    config = {"tree": {"tick_hz": -1}}
    with pytest.raises(jsonschema.ValidationError, match="-1"):
        jsonschema.validate(config, _schema("file-robot-config.json"))
