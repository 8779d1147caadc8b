"""The web view in a real headless browser: a replayed demo episode, live."""

from __future__ import annotations

import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from interfaces.keys import Keys
from interfaces.session import ZenohSettings, open_session
from robot_app.monitor import Monitor
from robot_app.recording import Replayer
from robot_app.webview import WebServer


def _until(what: str, check: Any, timeout: float = 20.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = check()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def test_page_shows_the_replayed_alert_and_follows_the_robot(
    demo_recording: tuple[Path, Any], browser: Any
) -> None:
    from selenium.webdriver.common.by import By

    path, run = demo_recording
    with open_session(ZenohSettings()) as session:
        monitor = Monitor(session, Keys())
        monitor.state.endpoint = "a replay of the demo"
        web = WebServer(monitor.state, "127.0.0.1", 0)
        url = web.start()
        player = Replayer(session, Keys(), path)
        try:
            browser.get(url)
            _until("the page", lambda: browser.find_element(By.ID, "pose").text)
            # A slow replay (the demo drives 156 steps in about a second) so the page
            # can be seen following the robot; poses are sampled as the page shows them.
            # Up to the outcome: the components stay up on the page (and in its picture).
            thread = threading.Thread(target=player.play, args=(0.3, None, True), daemon=True)
            thread.start()
            poses: list[str] = []
            end = time.monotonic() + 30
            while thread.is_alive() and time.monotonic() < end:
                text = browser.find_element(By.ID, "pose").text
                if text.startswith("pose") and (not poses or poses[-1] != text):
                    poses.append(text)
                time.sleep(0.1)
            thread.join(timeout=5)
            assert len(poses) >= 5, poses  # the page updated as the robot moved

            # The alert with its camera image, and the outcome.
            card = _until(
                "the alert card", lambda: browser.find_elements(By.CSS_SELECTOR, "#alerts .alert")
            )[0]
            assert "office" in card.text and "ACTIVE" in card.text
            img = card.find_element(By.CSS_SELECTOR, "img.alert-image")
            _until(
                "the alert image to load",
                lambda: browser.execute_script(
                    "return arguments[0].complete && arguments[0].naturalWidth", img
                ),
            )
            outcome = _until(
                "the outcome",
                lambda: browser.find_element(By.ID, "outcome").get_attribute("data-outcome"),
            )
            assert outcome == run.outcome.outcome == "alert"
            rows = browser.find_elements(By.CSS_SELECTOR, "#posterior tr[data-room]")
            assert rows[0].get_attribute("data-room") == "office"
            assert "next to search" in rows[0].text

            # The floor plan was drawn from the recorded map: rooms in colour, not blank.
            coloured = _until(
                "the floor plan",
                lambda: browser.execute_script(
                    "const c = document.getElementById('plan');"
                    "const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
                    "let n = 0; for (let i = 0; i < d.length; i += 4)"
                    "  if (d[i] !== d[i + 1] || d[i + 1] !== d[i + 2]) n++;"
                    "return n;"
                ),
            )
            assert coloured > 10_000
            timeline = browser.find_element(By.ID, "timeline").text
            assert "ALERT" in timeline and "OUTCOME" in timeline and "heard" in timeline
            if shot := _screenshot_dir():
                browser.set_window_size(1400, 1180)
                browser.save_screenshot(str(shot / "web_view.png"))
        finally:
            player.close()
            web.close()
            monitor.close()


def _screenshot_dir() -> Path | None:
    import os

    value = os.environ.get("HOME_EMERGENCY_SCREENSHOTS", "")
    return Path(value) if value else None


def test_page_refuses_other_host_names() -> None:
    """A web site that points its own DNS name at 127.0.0.1 cannot read the page."""
    from robot_app.monitor_state import MonitorState

    web = WebServer(MonitorState(), "127.0.0.1", 0)
    url = web.start()
    try:
        with urllib.request.urlopen(url + "state.json", timeout=5) as resp:
            assert resp.status == 200
        port = web.server_address[1]
        req = urllib.request.Request(url + "state.json", headers={"Host": f"evil.test:{port}"})
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=5)
        assert err.value.code == 403
    finally:
        web.close()
