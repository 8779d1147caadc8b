"""Object traits: how likely an object of a category is to cause a fire, a trip, or
harm a child (the research paper, §IV: "from an LLM prompt, cached").

Two providers share one protocol. :class:`TableTraitProvider` reads the curated
table in ``config/traits.yaml`` and works offline. :class:`LlmTraitProvider` asks
an OpenAI-compatible chat endpoint once per (category, trait), caches answers on
disk, and falls back to another provider (the table) when the endpoint is slow,
down or answers something that is not a probability.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import threading
import urllib.error
import urllib.request
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, Protocol

import pydantic
from pydantic import Field

from interfaces.documents import MiB, parse_json, read_text, read_yaml
from interfaces.files import atomic_write_text
from interfaces.validation import Document, StrictFloat, StrictInt, StrictStr, validate

log = logging.getLogger(__name__)

TRAITS = ("fire", "trip", "child_danger")
TRAITS_FORMAT = "homeemergency-traits"
CACHE_FORMAT = "homeemergency-trait-cache"
CACHE_VERSION = 1
MAX_CACHE_BYTES = 16 * MiB
_CONFIG = Path(__file__).resolve().parent.parent / "config"
DEFAULT_TABLE = _CONFIG / "traits.yaml"
DEFAULT_PROMPT = "config/prompts/traits.txt"


def _prompt_path(path: str | Path) -> Path:
    """A prompt file as given, else relative to the working directory, else to the project."""
    p = Path(path)
    if p.is_absolute() or p.is_file():
        return p
    shipped = _CONFIG.parent / p
    return shipped if shipped.is_file() else p


# What each trait asks, completing "how likely is a {object} to ...".
TRAIT_QUESTIONS: dict[str, str] = {
    "fire": "cause a fire",
    "trip": "make a person trip and fall",
    "child_danger": "seriously hurt a young child",
}


class TraitProvider(Protocol):
    """Anything that gives the trait probabilities of an object category."""

    def traits(self, category: str) -> dict[str, float]:
        """Every trait in :data:`TRAITS` mapped to a probability in [0, 1]."""
        ...


def normalise_category(category: str) -> str:
    """``"Coffee Maker"`` → ``"coffee_maker"``: the key used in tables and caches."""
    return re.sub(r"[\s\-]+", "_", category.strip().lower())


class HasCategory(Protocol):
    """What :func:`object_traits` needs of an object (e.g. ``sim_backend.scene.SceneObject``)."""

    @property
    def category(self) -> str: ...

    @property
    def traits(self) -> Mapping[str, float]: ...


def object_traits(obj: HasCategory, provider: TraitProvider) -> dict[str, float]:
    """An object's traits: values given with the object (a scene file's ``traits``)
    override the provider's answer for its category."""
    out = provider.traits(obj.category)
    for trait, value in obj.traits.items():
        if trait in TRAITS and 0.0 <= float(value) <= 1.0:
            out[trait] = float(value)
    return out


# --- the curated table --------------------------------------------------------------


class TableTraitProvider:
    """Traits from a table; unknown categories get the ``default`` row."""

    def __init__(self, table: Mapping[str, Mapping[str, float]]) -> None:
        if "default" not in table:
            raise ValueError("categories.default: the trait table needs a default row")
        default = _check_row(table["default"], "categories.default", required=True)
        self._rows: dict[str, dict[str, float]] = {}
        for name, row in table.items():
            checked = _check_row(row, f"categories.{name}", required=False)
            self._rows[normalise_category(name)] = {**default, **checked}

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_TABLE) -> TableTraitProvider:
        """Load a trait table (:class:`TraitsFile`); errors name the file and field."""
        doc = validate(TraitsFile, read_yaml(path, what="trait table"), str(path))
        return cls(
            {name: row.model_dump(exclude_none=True) for name, row in doc.categories.items()}
        )

    @property
    def categories(self) -> tuple[str, ...]:
        return tuple(sorted(self._rows))

    def known(self, category: str) -> bool:
        return normalise_category(category) in self._rows

    def traits(self, category: str) -> dict[str, float]:
        key = normalise_category(category)
        return dict(self._rows.get(key, self._rows["default"]))


def _check_row(row: Any, where: str, required: bool) -> dict[str, float]:
    if not isinstance(row, Mapping):
        raise ValueError(f"{where}: expected a mapping of trait → probability")
    out: dict[str, float] = {}
    for trait, value in row.items():
        if trait not in TRAITS:
            raise ValueError(f"{where}.{trait}: unknown trait; expected one of {', '.join(TRAITS)}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 1:
            raise ValueError(f"{where}.{trait}: expected a probability 0–1, got {value!r}")
        out[trait] = float(value)
    missing = [t for t in TRAITS if t not in out]
    if required and missing:
        raise ValueError(f"{where}: missing traits {', '.join(missing)}")
    return out


# --- the table's file format -------------------------------------------------------

TraitProbability = Annotated[
    StrictFloat, Field(ge=0.0, le=1.0, json_schema_extra={"expected": "a probability 0–1"})
]


class TraitRow(Document):
    """One category's traits; a trait left out comes from the ``default`` row."""

    fire: TraitProbability | None = None
    """How likely it is to cause a fire."""
    trip: TraitProbability | None = None
    """How likely it is to make a person trip and fall."""
    child_danger: TraitProbability | None = None
    """How likely it is to seriously hurt a young child."""


class TraitsFile(Document):
    """``config/traits.yaml`` (``homeemergency-traits``): trait probabilities per category."""

    format: Literal["homeemergency-traits"]
    version: StrictInt = Field(default=1, ge=1, le=1)
    traits: tuple[Literal["fire", "trip", "child_danger"], ...] = ("fire", "trip", "child_danger")
    categories: dict[Annotated[StrictStr, Field(min_length=1, max_length=200)], TraitRow] = Field(
        max_length=100_000
    )
    """Category → traits; needs a complete ``default`` row for categories not listed."""

    @pydantic.field_validator("categories")
    @classmethod
    def _complete_default(cls, value: dict[str, TraitRow]) -> dict[str, TraitRow]:
        row = value.get("default")
        if row is None:
            raise ValueError("the trait table needs a default row")
        missing = [t for t in TRAITS if getattr(row, t) is None]
        if missing:
            raise ValueError(f"default: missing traits {', '.join(missing)}")
        return value


# --- parsing an LLM's answer --------------------------------------------------------

# Longest phrases first so "very unlikely" is not read as "likely".
_WORDS: tuple[tuple[str, float], ...] = (
    ("almost certainly not", 0.02),
    ("extremely unlikely", 0.02),
    ("very unlikely", 0.05),
    ("highly unlikely", 0.05),
    ("almost certain", 0.95),
    ("extremely likely", 0.95),
    ("very likely", 0.85),
    ("highly likely", 0.85),
    ("quite likely", 0.75),
    ("somewhat likely", 0.55),
    ("not likely", 0.15),
    ("unlikely", 0.15),
    ("impossible", 0.0),
    ("certain", 0.95),
    ("probable", 0.7),
    ("likely", 0.7),
    ("possible", 0.35),
    ("moderate", 0.4),
    ("rare", 0.1),
    ("never", 0.0),
)
_PERCENT = re.compile(r"(\d{1,3}(?:\.\d+)?)\s*(?:%|percent\b)", re.IGNORECASE)
_DECIMAL = re.compile(r"(?<![\d.])(0?\.\d+|1\.0*|[01])(?![\d.]*\d)")


def parse_probability(text: str) -> float | None:
    """A probability from free text: ``0.3``, ``30%``, ``"very likely"``; None if none."""
    s = text.strip().lower()
    m = _PERCENT.search(s)
    if m:
        value = float(m.group(1)) / 100.0
        return value if 0.0 <= value <= 1.0 else None
    m = _DECIMAL.search(s)
    if m:
        value = float(m.group(1))
        return value if 0.0 <= value <= 1.0 else None
    for phrase, value in _WORDS:
        if re.search(rf"\b{phrase}\b", s):
            return value
    return None


# --- the LLM provider ---------------------------------------------------------------


class LlmTraitSettings(Document):
    """Where and how to ask an OpenAI-compatible chat endpoint for traits."""

    base_url: StrictStr = Field(default="http://127.0.0.1:8000", pattern=r"^https?://")
    """The server root."""
    model: StrictStr = "llava-v1.6"
    """The model name the endpoint serves."""
    prompt_file: StrictStr = DEFAULT_PROMPT
    """The prompt, with ``{object}`` and ``{trait}`` placeholders."""
    cache_path: StrictStr = "traits_cache.json"
    """Answers are cached here."""
    timeout_s: StrictFloat = Field(default=10.0, ge=0.1, le=300, json_schema_extra={"unit": "s"})
    """One request."""
    retries: StrictInt = Field(default=1, ge=0, le=10)
    """Extra attempts after a failure."""
    api_key_env: StrictStr = ""
    """Name of an environment variable holding a bearer token."""


class LlmError(RuntimeError):
    """The endpoint failed or answered something that is not a probability."""


class LlmTraitProvider:
    """Traits from an LLM, asked once per category and trait, cached on disk."""

    def __init__(
        self,
        base_url: str,
        model: str,
        prompt_file: str | Path,
        cache_path: str | Path,
        timeout_s: float = 10.0,
        retries: int = 1,
        fallback: TraitProvider | None = None,
        api_key: str | None = None,
    ) -> None:
        LlmTraitSettings(
            base_url=base_url,
            model=model,
            prompt_file=str(prompt_file),
            cache_path=str(cache_path),
            timeout_s=timeout_s,
            retries=retries,
        )
        self.base_url = base_url.rstrip("/")
        self.model = model
        self.prompt = _prompt_path(prompt_file).read_text(encoding="utf-8")
        if "{object}" not in self.prompt or "{trait}" not in self.prompt:
            raise ValueError(
                f"{prompt_file}: the prompt needs {{object}} and {{trait}} placeholders"
            )
        self.cache_path = Path(cache_path)
        self.timeout_s = timeout_s
        self.retries = retries
        self.fallback: TraitProvider = fallback or TableTraitProvider.from_yaml()
        self.api_key = api_key
        self._lock = threading.Lock()
        self._cache = self._load_cache()
        self._failed: set[tuple[str, str]] = set()  # asked and failed this run: do not re-ask

    @classmethod
    def from_settings(
        cls, settings: LlmTraitSettings, fallback: TraitProvider | None = None
    ) -> LlmTraitProvider:
        key = os.environ.get(settings.api_key_env) if settings.api_key_env else None
        return cls(
            settings.base_url,
            settings.model,
            settings.prompt_file,
            settings.cache_path,
            settings.timeout_s,
            settings.retries,
            fallback,
            key,
        )

    @property
    def endpoint(self) -> str:
        root = self.base_url if self.base_url.endswith("/v1") else f"{self.base_url}/v1"
        return f"{root}/chat/completions"

    def traits(self, category: str) -> dict[str, float]:
        key = normalise_category(category)
        with self._lock:
            cached = dict(self._cache.get(key, {}))
        out: dict[str, float] = {}
        fallback: dict[str, float] | None = None
        changed = False
        for trait in TRAITS:
            if trait in cached:
                out[trait] = cached[trait]
                continue
            value = None
            if (key, trait) not in self._failed:
                try:
                    value = self.ask(key, trait)
                except LlmError as exc:
                    log.warning("trait %s of %r: %s; using the fallback table", trait, key, exc)
                    self._failed.add((key, trait))
            if value is None:
                fallback = fallback or self.fallback.traits(key)
                out[trait] = fallback[trait]
            else:
                out[trait] = value
                cached[trait] = value
                changed = True
        if changed:
            with self._lock:
                self._cache[key] = {**self._cache.get(key, {}), **cached}
                self._save_cache()
        return out

    def ask(self, category: str, trait: str) -> float:
        """One question to the endpoint, retried; raises :class:`LlmError`."""
        question = self.prompt.replace("{object}", category.replace("_", " ")).replace(
            "{trait}", TRAIT_QUESTIONS[trait]
        )
        body = json.dumps(
            {
                "model": self.model,
                "messages": [{"role": "user", "content": question}],
                "temperature": 0.0,
                "max_tokens": 16,
            }
        ).encode("utf-8")
        headers = {"Content-Type": "application/json"}
        if self.api_key:
            headers["Authorization"] = f"Bearer {self.api_key}"
        last = "no attempt"
        for _ in range(self.retries + 1):
            request = urllib.request.Request(
                self.endpoint, data=body, headers=headers, method="POST"
            )
            try:
                with urllib.request.urlopen(request, timeout=self.timeout_s) as resp:
                    reply = json.loads(resp.read().decode("utf-8"))
                text = reply["choices"][0]["message"]["content"]
            except urllib.error.HTTPError as exc:
                last = f"HTTP {exc.code} from {self.endpoint}"
                continue
            except (urllib.error.URLError, TimeoutError, ConnectionError) as exc:
                last = f"no answer from {self.endpoint} within {self.timeout_s} s ({exc})"
                continue
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                last = f"malformed reply from {self.endpoint} ({type(exc).__name__}: {exc})"
                continue
            value = parse_probability(str(text))
            if value is None or not math.isfinite(value):
                last = f"answer is not a probability: {str(text)[:80]!r}"
                continue
            return value
        raise LlmError(last)

    def _load_cache(self) -> dict[str, dict[str, float]]:
        if not self.cache_path.exists():
            return {}
        try:
            doc = parse_json(read_text(self.cache_path, MAX_CACHE_BYTES), str(self.cache_path))
            if doc.get("format") != CACHE_FORMAT:
                raise ValueError(f"format is {doc.get('format')!r}")
            entries = doc["models"].get(self.model, {})
            return {
                str(c): {str(t): float(v) for t, v in row.items() if t in TRAITS}
                for c, row in entries.items()
            }
        except (OSError, ValueError, KeyError, AttributeError, TypeError) as exc:
            # A cache is only a cache: start afresh rather than refuse to run.
            log.warning("%s: ignoring unreadable trait cache (%s)", self.cache_path, exc)
            return {}

    def _save_cache(self) -> None:
        models: dict[str, Any] = {}
        try:
            doc = parse_json(read_text(self.cache_path, MAX_CACHE_BYTES), str(self.cache_path))
            if isinstance(doc, dict) and doc.get("format") == CACHE_FORMAT:
                models = dict(doc.get("models", {}))
        except (OSError, ValueError):
            models = {}
        models[self.model] = self._cache
        text = json.dumps(
            {"format": CACHE_FORMAT, "version": CACHE_VERSION, "models": models},
            indent=1,
            sort_keys=True,
        )
        atomic_write_text(self.cache_path, text + "\n")
