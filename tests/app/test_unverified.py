"""A robot that heard trouble and could not verify it tells someone: its own kind of alert."""

from __future__ import annotations

import threading
import time

import pytest
import zenoh

from interfaces.keys import Keys
from interfaces.messages import Alert, decode
from interfaces.session import payload_bytes
from robot_app.config import load_config
from robot_app.demo import demo_episode
from robot_app.launch import EpisodeRun, run_episode
from sim_backend.scene import Scene
from sim_backend.world import SimSettings
from tests.perception.vlm_server import Behaviour, ScriptedVlmServer, unused_port


def _run_with_vlm(
    example_scene: Scene, session: zenoh.Session, base_url: str
) -> tuple[list[Alert], float, EpisodeRun]:
    alerts: list[Alert] = []
    got = threading.Event()
    t_alert: list[float] = []

    def on_alert(sample: zenoh.Sample) -> None:
        alerts.append(decode(Alert, payload_bytes(sample)))
        t_alert.append(time.monotonic())
        got.set()

    sub = session.declare_subscriber(Keys().alert, on_alert)
    cfg = load_config(
        overrides={"verify.backend": "vlm", "vlm.base_url": base_url, "vlm.timeout_s": 2.0}
    )
    t0 = time.monotonic()  # the demo episode's sound plays as it starts
    # The exact pseudo-truth direction: the reasoning names the room it points to.
    exact = SimSettings(direction="exact")
    run = run_episode(example_scene, demo_episode(positive=True), cfg, exact, session=session)
    got.wait(5.0)
    sub.undeclare()  # type: ignore[no-untyped-call]
    return alerts, (t_alert[0] - t0) if t_alert else float("inf"), run


def test_vlm_down_ends_with_a_could_not_verify_alert_within_60_s(
    example_scene: Scene, session: zenoh.Session
) -> None:
    alerts, after_s, run = _run_with_vlm(
        example_scene, session, f"http://127.0.0.1:{unused_port()}"
    )
    assert run.outcome is not None and run.outcome.outcome == "alert"
    assert "could not verify" in run.outcome.message
    assert alerts, "no alert at all"
    alert = alerts[0]
    assert alert.kind == "could_not_verify"
    assert alert.reasoning == "heard Thump, thud from the office, could not verify"
    assert alert.image_jpeg_b64, "the best view goes with it, so a person can look"
    assert after_s < 60.0


@pytest.mark.parametrize(
    "behaviour",
    [Behaviour("answer", text="Banana banana."), Behaviour("status", status=503)],
    ids=["nonsense", "server-error"],
)
def test_a_vlm_talking_nonsense_or_failing_is_never_a_no(
    example_scene: Scene, session: zenoh.Session, behaviour: Behaviour
) -> None:
    with ScriptedVlmServer(behaviour) as server:
        alerts, _, run = _run_with_vlm(example_scene, session, server.base_url)
    assert run.outcome is not None and run.outcome.outcome == "alert"
    assert alerts and alerts[0].kind == "could_not_verify"
