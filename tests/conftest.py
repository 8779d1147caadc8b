"""Shared fixtures: the example home, embedded Zenoh sessions, a clean blackboard."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import py_trees
import pytest
import zenoh

from interfaces.session import ZenohSettings, open_session
from sim_backend.scene import Scene, load_scene

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_HOME = ROOT / "sim_backend" / "homes" / "example_home.json"


@pytest.fixture(autouse=True)
def clean_blackboard() -> Iterator[None]:
    # The py_trees blackboard is process-global: no test may see another's keys.
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


@pytest.fixture(scope="session")
def example_scene() -> Scene:
    return load_scene(EXAMPLE_HOME)


@pytest.fixture
def session() -> Iterator[zenoh.Session]:
    """An embedded session: no sockets, scouting off."""
    with open_session(ZenohSettings()) as s:
        yield s


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port
