"""VlmClient against a real local HTTP server speaking the chat-completions API."""

from __future__ import annotations

import base64
import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

from perception.vlm import VlmClient, VlmSettings, parse_answer


def _load_helper() -> ModuleType:
    # Loaded by path: tests/ is not a package, and the name must not clash with
    # the real ``perception`` package.
    path = Path(__file__).with_name("vlm_server.py")
    spec = importlib.util.spec_from_file_location("he_test_vlm_server", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


srv = _load_helper()
Behaviour = srv.Behaviour
ScriptedVlmServer = srv.ScriptedVlmServer


def _jpeg() -> bytes:
    img = np.zeros((48, 64, 3), np.uint8)
    cv2.rectangle(img, (10, 10), (40, 30), (0, 0, 255), -1)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return bytes(buf.tobytes())


def _client(base_url: str, **kw: object) -> VlmClient:
    opts: dict[str, object] = {"timeout_s": 2.0, "retries": 2, "backoff_s": 0.01}
    opts.update(kw)
    return VlmClient(VlmSettings(base_url=base_url, **opts))  # type: ignore[arg-type]


def test_request_is_openai_chat_with_prompt_and_data_uri_images() -> None:
    jpeg = _jpeg()
    with ScriptedVlmServer(Behaviour(text="Yes. A person is lying on the floor by the sofa.")) as s:
        v = _client(s.base_url + "/v1", model="llava:13b").verify([jpeg, jpeg], "kitchen")
    assert s.paths == ["/v1/chat/completions"]
    req = s.requests[0]
    assert req["model"] == "llava:13b" and req["stream"] is False
    parts = req["messages"][0]["content"]
    assert parts[0]["type"] == "text" and "yes" in parts[0]["text"].lower()
    assert "kitchen" in parts[0]["text"]
    urls = [p["image_url"]["url"] for p in parts[1:]]
    assert len(urls) == 2
    prefix = "data:image/jpeg;base64,"
    assert all(u.startswith(prefix) for u in urls)
    assert base64.b64decode(urls[0][len(prefix) :]) == jpeg
    assert (v.outcome, v.emergency_class) == ("emergency", "fall")
    assert "sofa" in v.reasoning and v.raw.startswith("Yes.")


def test_api_key_comes_from_the_named_environment_variable(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("HE_TEST_VLM_KEY", "s3cret")
    with ScriptedVlmServer() as s:
        v = _client(s.base_url, api_key_env="HE_TEST_VLM_KEY").verify([_jpeg()])
    assert s.headers[0].get("Authorization") == "Bearer s3cret"
    assert v.outcome == "no_emergency"


@pytest.mark.parametrize(
    ("text", "outcome", "cls"),
    [
        ("Yes. There are flames coming from the pan on the stove.", "emergency", "fire"),
        ("**Yes**, a person has fallen near the bed; there is no fire.", "emergency", "fall"),
        ("Answer: no. The living room looks normal.", "no_emergency", ""),
        ("No, nobody is on the floor and nothing is burning.", "no_emergency", ""),
        ("No one is visible; the kitchen is tidy.", "no_emergency", ""),
        ("I cannot determine whether anyone is in danger from this image.", "unverified", ""),
        ("No. However, I cannot determine what the dark shape is.", "unverified", ""),
        ("Yes. ... On reflection, No.", "unverified", ""),
        ("The image shows a kitchen with a toaster.", "unverified", ""),
        ("", "unverified", ""),
        ("Yes. Water is flooding the bathroom floor.", "emergency", "other"),
        ("Verdict: YES - thick smoke fills the hallway.", "emergency", "fire"),
        ("After looking carefully, my answer is: no.", "no_emergency", ""),
    ],
)
def test_free_text_answers_parse_robustly(text: str, outcome: str, cls: str) -> None:
    v = parse_answer(text)
    assert (v.outcome, v.emergency_class) == (outcome, cls), v
    if outcome == "unverified":
        assert v.confidence == 0.0
    else:
        assert 0.5 <= v.confidence <= 1.0


def test_server_error_is_retried_then_answered() -> None:
    script = (
        Behaviour("status", status=503),
        Behaviour("status", status=500),
        Behaviour(text="No. All clear."),
    )
    with ScriptedVlmServer(*script) as s:
        v = _client(s.base_url).verify([_jpeg()])
    assert len(s.requests) == 3
    assert v.outcome == "no_emergency"


def test_persistent_server_error_is_unverified_not_no() -> None:
    with ScriptedVlmServer(Behaviour("status", status=500)) as s:
        v = _client(s.base_url, retries=1).verify([_jpeg()])
    assert len(s.requests) == 2
    assert v.outcome == "unverified" and "HTTP 500" in v.error


def test_client_error_is_not_retried() -> None:
    with ScriptedVlmServer(Behaviour("status", status=400)) as s:
        v = _client(s.base_url).verify([_jpeg()])
    assert len(s.requests) == 1
    assert v.outcome == "unverified" and "HTTP 400" in v.error


def test_slow_endpoint_times_out_as_unverified() -> None:
    with ScriptedVlmServer(Behaviour("slow", delay_s=5.0)) as s:
        t0 = time.monotonic()
        v = _client(s.base_url, timeout_s=0.3).verify([_jpeg()])
        elapsed = time.monotonic() - t0
    assert v.outcome == "unverified" and "timed out" in v.error
    assert elapsed < 2.0  # one attempt: a slow model is not retried by default
    assert len(s.requests) == 1


def test_refused_connection_is_retried_then_unverified() -> None:
    port = srv.unused_port()
    v = _client(f"http://127.0.0.1:{port}", retries=2).verify([_jpeg()])
    assert v.outcome == "unverified"
    assert "cannot reach" in v.error


def test_malformed_json_is_unverified() -> None:
    with ScriptedVlmServer(Behaviour("malformed")) as s:
        v = _client(s.base_url).verify([_jpeg()])
    assert v.outcome == "unverified" and "malformed" in v.error
    assert len(s.requests) == 1


def test_dropped_connection_is_unverified() -> None:
    with ScriptedVlmServer(Behaviour("drop")) as s:
        v = _client(s.base_url, retries=1).verify([_jpeg()])
    assert v.outcome == "unverified" and v.error
    assert len(s.requests) == 2


def test_bad_images_are_rejected_clearly() -> None:
    client = _client("http://127.0.0.1:9")
    with pytest.raises(ValueError, match="at least one"):
        client.verify([])
    with pytest.raises(ValueError, match=r"images\[1\]"):
        client.verify([_jpeg(), b"\x89PNG...."])


def test_settings_are_validated_naming_the_field(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="base_url"):
        VlmSettings(base_url="localhost:8080")
    with pytest.raises(ValueError, match="timeout_s"):
        VlmSettings(timeout_s=0)
    with pytest.raises(FileNotFoundError, match="prompt_file"):
        VlmClient(VlmSettings(prompt_file=str(tmp_path / "missing.txt")))


def test_shipped_prompt_asks_for_yes_or_no_first() -> None:
    prompt = VlmClient().prompt.lower()
    assert "yes" in prompt and "no" in prompt
    assert "fall" in prompt and "fire" in prompt
