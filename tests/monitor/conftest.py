"""Fixtures for watching a robot: a recorded demo episode, a headless Chromium."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from robot_app.config import load_config
from robot_app.demo import demo_episode, example_scene_path
from robot_app.recording import record_episode
from sim_backend.scene import load_scene


@pytest.fixture(scope="session")
def demo_recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    """The demo fall, run for real and recorded to MCAP once for the whole session."""
    out = tmp_path_factory.mktemp("rec") / "demo-fall.mcap"
    run = record_episode(load_scene(example_scene_path()), demo_episode(), load_config(), out)
    return out, run


def _chromium() -> tuple[str, str] | None:
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


@pytest.fixture
def browser() -> Iterator[object]:
    """Debian's Chromium, headless, driven by Selenium through Debian's chromedriver.

    The paths are given explicitly so Selenium never tries to download a driver.
    """
    found = _chromium()
    if found is None:
        pytest.skip("chromium and chromium-driver are not installed (make test installs them)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(arg)
    options.add_argument("--window-size=1400,1000")
    driver = webdriver.Chrome(service=Service(found[1]), options=options)
    try:
        yield driver
    finally:
        driver.quit()
