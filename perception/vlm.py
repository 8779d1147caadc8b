"""Emergency verification by a vision-language model behind an OpenAI-compatible endpoint.

The research asked LLaVA 1.6 whether an image shows a fallen person, a fire or
another emergency, answering yes or no and then why. llama.cpp's server, Ollama
and vLLM all serve LLaVA-class models behind ``POST /v1/chat/completions``, so
this client speaks that API with the standard library only: the prompt as text,
each image as an ``image_url`` data URI.

A verdict is never silently "no": a slow, refusing or broken endpoint, or a reply
that is not a clear yes/no, gives ``outcome="unverified"`` with the reason, and the
tree decides what to do (look again, another viewpoint, alert anyway).
"""

from __future__ import annotations

import base64
import json
import logging
import os
import re
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from interfaces.validation import Document, StrictBool, StrictFloat, StrictInt, StrictStr

log = logging.getLogger(__name__)

Outcome = Literal["emergency", "no_emergency", "unverified"]
_REPO_ROOT = Path(__file__).resolve().parents[1]


class VlmSettings(Document):
    base_url: StrictStr = Field(default="http://127.0.0.1:8080", pattern=r"^https?://[^/\s]+")
    """The server root (``http://host:port``); a trailing ``/v1`` is accepted too."""
    model: StrictStr = Field(default="llava-v1.6-mistral-7b", min_length=1)
    """The model name the endpoint serves."""
    api_key_env: StrictStr = ""
    """Name of the environment variable holding a bearer token; "" sends none."""
    timeout_s: StrictFloat = Field(default=30.0, gt=0, le=3600)
    """One request."""
    retries: StrictInt = Field(default=2, ge=0, le=10)
    """Extra attempts after a 5xx, 429 or refused connection."""
    backoff_s: StrictFloat = Field(default=0.5, ge=0, le=60)
    """First wait between attempts, doubled each time."""
    retry_on_timeout: StrictBool = False
    """A slow model rarely gets faster on retry."""
    max_tokens: StrictInt = Field(default=200, ge=1, le=8192)
    """Longest answer asked for."""
    temperature: StrictFloat = Field(default=0.0, ge=0, le=2)
    """Sampling temperature."""
    prompt_file: StrictStr = "config/prompts/verify.txt"
    """Relative paths are looked up from the working directory, then the repository."""

    @property
    def endpoint(self) -> str:
        root = self.base_url.rstrip("/")
        if root.endswith("/v1"):
            root = root[:-3]
        return f"{root}/v1/chat/completions"


@dataclass(frozen=True)
class Verdict:
    outcome: Outcome
    emergency_class: str  # "fall" | "fire" | "other" | "" (no emergency / unverified)
    confidence: float
    reasoning: str
    raw: str  # the model's text, or what went wrong talking to it
    error: str = ""  # "" or why the endpoint gave no usable answer


def load_prompt(path: str) -> str:
    p = Path(path)
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, _REPO_ROOT / p]
    for c in candidates:
        if c.is_file():
            text = c.read_text(encoding="utf-8").strip()
            if not text:
                raise ValueError(f"prompt_file: {c} is empty")
            return text
    raise FileNotFoundError(f"prompt_file: {path!r} not found (looked in {candidates})")


# --- answer parsing --------------------------------------------------------------

_MARKUP = re.compile(r"[*_`#>]+")
_LEAD = re.compile(
    r"^\W*(?:(?:final\s+)?(?:answer|verdict|response|emergency)\s*[:=\-]?\s*)?\W*(yes|no)\b",
    re.IGNORECASE,
)
_MARKED = re.compile(r"\b(?:answer|verdict)\s*(?:is)?\s*[:=\-]?\s*\W*(yes|no)\b", re.IGNORECASE)
# An answer word standing alone as a sentence: "Yes." / "No," at a sentence start.
_BARE = re.compile(
    r"(?:^|[.!?\n]\s*)(yes|no)\s*(?:[.,!:;]|$)|[,:]\s*(yes|no)\s*(?:[.!;]|$)",
    re.IGNORECASE | re.MULTILINE,
)
_UNSURE = re.compile(
    r"\b(?:can ?not|can't|unable to|impossible to|hard to|difficult to)\s+"
    r"(?:determine|tell|say|see the image|assess|confirm|be sure)\b"
    r"|\bnot (?:sure|certain)\b|\bunclear\b|\bno image\b|\bas an ai\b",
    re.IGNORECASE,
)
_HEDGE = re.compile(
    r"\b(?:possibly|might|may|appears?|seems?|could|likely|potential)\b", re.IGNORECASE
)
_NEGATION = re.compile(r"\b(?:no|not|without|nor|never|any)\s+(?:\w+\s+){0,2}$", re.IGNORECASE)
_CLASS_WORDS = {
    "fire": re.compile(r"\b(?:fire|flames?|burning|burnt|smoke|smoky|blaze|ablaze)\b", re.I),
    "fall": re.compile(
        r"\b(?:fallen|fell|falls?|lying on the (?:\w+ )?(?:floor|ground)|on the (?:\w+ )?floor|"
        r"on the ground|"
        r"collapsed|slumped|unconscious|lying motionless)\b",
        re.I,
    ),
}


def _mentions(text: str, pattern: re.Pattern[str]) -> list[int]:
    """Start offsets of non-negated matches ("no fire" is not a mention of fire)."""
    out = []
    for m in pattern.finditer(text):
        if not _NEGATION.search(text[max(0, m.start() - 40) : m.start()]):
            out.append(m.start())
    return out


def classify_reason(text: str) -> str:
    """ "fire", "fall" or "other" from the model's explanation."""
    hits = {name: _mentions(text, pat) for name, pat in _CLASS_WORDS.items()}
    found = {k: v for k, v in hits.items() if v}
    if not found:
        return "other"
    # Most mentions wins; ties go to the one mentioned first.
    return sorted(found, key=lambda k: (-len(found[k]), found[k][0]))[0]


def parse_answer(text: str) -> Verdict:
    """Turn a free-text VLM answer into a verdict; anything unclear is "unverified"."""
    raw = text
    clean = _MARKUP.sub("", text).strip()
    if not clean:
        return Verdict("unverified", "", 0.0, "the model returned an empty answer", raw)
    lead = _LEAD.match(clean)
    confidence = 0.9
    if lead:
        answer = lead.group(1).lower()
        reasoning = clean[lead.end() :].lstrip(" .,:;!-\n").strip()
    else:
        marked = _MARKED.search(clean)
        if marked is None:
            why = "the model did not answer yes or no"
            if _UNSURE.search(clean):
                why = "the model could not decide"
            return Verdict("unverified", "", 0.0, f"{why}: {clean[:200]}", raw)
        answer = marked.group(1).lower()
        reasoning = clean
        confidence = 0.7
    bare = {(m.group(1) or m.group(2)).lower() for m in _BARE.finditer(clean)}
    marks = {m.group(1).lower() for m in _MARKED.finditer(clean)}
    if len(bare | marks | {answer}) > 1:
        return Verdict("unverified", "", 0.0, f"contradictory answer: {clean[:200]}", raw)
    if _UNSURE.search(clean):
        if answer == "no":  # a hedged "no" must not clear a room
            return Verdict("unverified", "", 0.0, f"the model could not decide: {clean[:200]}", raw)
        confidence = min(confidence, 0.6)
    if answer == "no":
        return Verdict("no_emergency", "", confidence, reasoning, raw)
    if _HEDGE.search(reasoning):
        confidence = min(confidence, 0.75)
    return Verdict("emergency", classify_reason(reasoning), confidence, reasoning, raw)


def _message_text(doc: Any) -> str:
    """The assistant text of a chat-completions reply; ValueError when there is none."""
    if not isinstance(doc, dict):
        raise ValueError("reply is not a JSON object")
    choices = doc.get("choices")
    if not isinstance(choices, list) or not choices or not isinstance(choices[0], dict):
        raise ValueError("reply has no choices")
    msg = choices[0].get("message")
    content = msg.get("content") if isinstance(msg, dict) else choices[0].get("text")
    if isinstance(content, list):  # content parts
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if not isinstance(content, str):
        raise ValueError("reply has no message content")
    return content


# --- client ---------------------------------------------------------------------


class VlmClient:
    """Ask the VLM whether the images show an emergency. Thread-safe (no shared state)."""

    def __init__(self, settings: VlmSettings | None = None) -> None:
        self.settings = settings or VlmSettings()
        self.prompt = load_prompt(self.settings.prompt_file)

    def request_body(self, images: list[bytes], context: str = "") -> dict[str, Any]:
        if not images:
            raise ValueError("images: expected at least one JPEG image")
        parts: list[dict[str, Any]] = []
        text = self.prompt if not context else f"{self.prompt}\n\nContext: {context.strip()}"
        parts.append({"type": "text", "text": text})
        for i, jpeg in enumerate(images):
            if not isinstance(jpeg, bytes | bytearray) or not jpeg.startswith(b"\xff\xd8"):
                raise ValueError(f"images[{i}]: expected JPEG bytes (starting FF D8)")
            uri = "data:image/jpeg;base64," + base64.b64encode(bytes(jpeg)).decode("ascii")
            parts.append({"type": "image_url", "image_url": {"url": uri}})
        return {
            "model": self.settings.model,
            "messages": [{"role": "user", "content": parts}],
            "max_tokens": self.settings.max_tokens,
            "temperature": self.settings.temperature,
            "stream": False,
        }

    def verify(self, images: list[bytes], context: str = "") -> Verdict:
        """One verification; never raises for endpoint trouble (only for bad images)."""
        body = json.dumps(self.request_body(images, context)).encode("utf-8")
        s = self.settings
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if s.api_key_env:
            key = os.environ.get(s.api_key_env, "")
            if key:
                headers["Authorization"] = f"Bearer {key}"
        wait = s.backoff_s
        last_error = ""
        for attempt in range(s.retries + 1):
            if attempt:
                time.sleep(wait)  # backoff between attempts against a real server
                wait *= 2.0
            retry, result, last_error = self._attempt(body, headers)
            if result is not None:
                return result
            if not retry:
                break
            log.info("vlm: attempt %d failed (%s)", attempt + 1, last_error)
        log.warning("vlm: no usable answer: %s", last_error)
        return Verdict("unverified", "", 0.0, f"VLM unavailable: {last_error}", "", last_error)

    def _attempt(self, body: bytes, headers: dict[str, str]) -> tuple[bool, Verdict | None, str]:
        """(retry?, verdict or None, error)."""
        s = self.settings
        req = urllib.request.Request(s.endpoint, data=body, headers=headers, method="POST")
        try:
            with urllib.request.urlopen(req, timeout=s.timeout_s) as resp:
                data = resp.read()
        except urllib.error.HTTPError as exc:
            detail = exc.read()[:200].decode("utf-8", "replace")
            retry = exc.code >= 500 or exc.code == 429
            return retry, None, f"HTTP {exc.code} from {s.endpoint}: {detail}"
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, TimeoutError):
                return s.retry_on_timeout, None, f"timed out after {s.timeout_s} s"
            return True, None, f"cannot reach {s.endpoint}: {exc.reason}"
        except TimeoutError:
            return s.retry_on_timeout, None, f"timed out after {s.timeout_s} s"
        except (ConnectionError, OSError) as exc:  # reset or closed mid-reply
            return True, None, f"connection to {s.endpoint} failed: {exc}"
        try:
            text = _message_text(json.loads(data))
        except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
            excerpt = data[:200].decode("utf-8", "replace")
            return False, None, f"malformed reply ({exc}): {excerpt}"
        return False, parse_answer(text), ""
