"""The deployed shape, end to end: the robot composition started as the systemd unit starts it.

- the robot: the unit's ``ExecStart`` (install paths mapped onto this checkout, the
  shipped ``config/robot.yaml``, no scene), ``$STATE_DIRECTORY``, a notify socket
  this test reads, the drop-in's extra arguments naming the stand-in hardware;
- the base: the simulator serving only the base driver contract, in another
  process (``run --only sim_base``);
- the microphone: a WAV file through the real microphone code path
  (``microphone.device: wav:FILE``), written once the robot says it is listening and
  the base's odometry arrives;
- the camera: a video file through the real camera code path;
- the VLM: a scripted OpenAI-compatible server over real HTTP on 127.0.0.1;
- the caregiver: a plain Zenoh client in its own process, no project imports.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import zenoh

from interfaces.base_driver import Odometry
from interfaces.keys import Keys
from interfaces.messages import Health, decode
from interfaces.session import ZenohSettings, open_session, payload_bytes
from perception.wav_source import write_wav
from robot_app.explore import exploration_episode
from sim_backend.bench.latency import render_timeline
from sim_backend.scene import Scene
from tests.app.systemd_notify import NotifySocket
from tests.conftest import EXAMPLE_HOME, ROOT, free_port
from tests.perception.vlm_server import Behaviour, ScriptedVlmServer, unused_port
from world_model.home_map import load_home_map
from world_model.maps import grid_from_info
from world_model.pdsg import SceneGraph
from world_model.routine import RoutineModel

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

UNIT = ROOT / "config" / "systemd" / "home-emergency.service"
PREFIX = "/opt/home-emergency/"
CLI = [sys.executable, "-m", "robot_app.cli"]
FALL_ROOM = "bedroom"  # the robot starts in the office: it must drive there
YES = "Yes. A person is lying on the floor, not moving."
NO = "No. The room is empty; nobody is on the floor."


def unit_exec_start() -> list[str]:
    """The unit's ExecStart words."""
    for line in UNIT.read_text(encoding="utf-8").splitlines():
        if line.startswith("ExecStart="):
            return shlex.split(line.removeprefix("ExecStart="))
    raise AssertionError("the unit has no ExecStart")


def unit_command(zenoh_file: Path, extra: list[str]) -> list[str]:
    """ExecStart with the install prefix mapped onto this checkout; ``$VAR`` words become
    ``extra`` (what a drop-in's ``Environment=`` would give), as systemd splits them."""
    out: list[str] = []
    for word in unit_exec_start():
        if word == PREFIX + ".venv/bin/home-emergency":
            out += CLI
        elif word.startswith("$"):
            out += extra
        elif word.endswith(".json5"):
            out.append(str(zenoh_file))
        elif word.startswith(PREFIX):
            out.append(str(ROOT / word.removeprefix(PREFIX)))
        else:
            out.append(word)
    return out


CAREGIVER = textwrap.dedent(
    """
    import base64, json, sys, threading, time
    import zenoh

    endpoint, key, timeout = sys.argv[1], sys.argv[2], float(sys.argv[3])
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": "client",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }))
    got = threading.Event()

    def on_alert(sample):
        doc = json.loads(sample.payload.to_bytes())
        image = base64.b64decode(doc.get("image_jpeg_b64", ""))
        doc["image_jpeg_b64"] = len(image)
        doc["image_magic"] = image[:3].hex()
        print(json.dumps(doc), flush=True)
        got.set()

    deadline = time.monotonic() + timeout
    while True:  # the robot may still be starting (slowly on a busy machine): retry like any client
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                sys.exit("the robot never answered on " + endpoint)
            time.sleep(0.2)
    with session:
        sub = session.declare_subscriber(key, on_alert)
        print("ready", flush=True)
        got.wait(timeout)
    """
)


@dataclass
class Home:
    """A state directory the way ``home-emergency explore`` leaves it, plus a learned routine."""

    state: Path
    graph: SceneGraph
    start: tuple[float, float, float]
    fall_at: tuple[float, float]
    files: Path


def _open_spot(state: Path, room: str) -> tuple[float, float]:
    grid = grid_from_info(load_home_map(state / "map.json"))
    clearance = np.where(grid.room_index == grid.room_ids.index(room), grid.clearance(), 0.0)
    cell = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    return grid.to_world((int(cell[0]), int(cell[1])))


@pytest.fixture(scope="module")
def explored(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The example home explored once with the user's command (P-DSG and map)."""
    state = tmp_path_factory.mktemp("explored")
    subprocess.run(
        [*CLI, "explore", "--state-dir", str(state), "--no-picture"],
        check=True,
        capture_output=True,
        timeout=180,
        cwd=ROOT,
    )
    return state


@pytest.fixture
def home(explored: Path, tmp_path: Path, example_scene: Scene) -> Home:
    state = tmp_path / "state"
    state.mkdir()
    for name in ("map.json", "pdsg.json"):
        (state / name).write_bytes((explored / name).read_bytes())
    graph = SceneGraph.load(state / "pdsg.json")
    # Weeks of sightings: the person is in the office at this hour. Enough for the
    # learned heatmap to replace the given (uniform) one.
    now = time.time()
    with RoutineModel(state / "routine.sqlite", graph.room_ids) as routine:
        for day in range(1, 26):
            routine.record_sighting(now - day * 86400.0, FALL_ROOM)
    files = tmp_path / "files"
    files.mkdir()
    writer = cv2.VideoWriter(
        str(files / "camera.avi"), cv2.VideoWriter.fourcc(*"MJPG"), 5.0, (320, 240)
    )
    for i in range(10):
        frame = np.full((240, 320, 3), 40 + 10 * i, np.uint8)
        cv2.putText(frame, f"frame {i}", (20, 120), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255,) * 3)
        writer.write(frame)
    writer.release()
    start = exploration_episode(example_scene).start
    return Home(state, graph, start, _open_spot(state, FALL_ROOM), files)


def _fall_recording(scene: Scene, home: Home) -> np.ndarray[Any, Any]:
    pcm, _ = render_timeline(
        scene, home.start, [("person_fall", home.fall_at, 1.5)], 7.0, np.random.default_rng(3)
    )
    return pcm


@dataclass
class Robot:
    proc: subprocess.Popen[bytes]
    notify: NotifySocket
    log: Path
    endpoint: str

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=30)
        finally:
            self.notify.close()

    def text(self) -> str:
        return self.log.read_text(errors="replace")


@dataclass
class Deployment:
    tmp: Path
    port: int
    procs: list[subprocess.Popen[bytes] | subprocess.Popen[str]] = field(default_factory=list)
    # Closed at the end even when an assertion fails: an open session keeps pytest from exiting.
    sessions: list[zenoh.Session] = field(default_factory=list)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def zenoh_file(self) -> Path:
        shipped = (ROOT / "config" / "zenoh" / "robot.json5").read_text(encoding="utf-8")
        path = self.tmp / "zenoh.json5"
        path.write_text(shipped.replace("tcp/127.0.0.1:7447", self.endpoint), encoding="utf-8")
        return path

    def start_robot(self, state: Path, extra: list[str], name: str = "robot") -> Robot:
        sock = self.tmp / f"{name}.notify"
        notify = NotifySocket(sock)
        log = self.tmp / f"{name}.log"
        env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "STATE_DIRECTORY": str(state),
            "NOTIFY_SOCKET": str(sock),
            "WATCHDOG_USEC": "4000000",
        }
        proc = subprocess.Popen(
            unit_command(self.zenoh_file(), extra),
            stdout=log.open("wb"),
            stderr=subprocess.STDOUT,
            env=env,
            cwd=self.tmp,
            start_new_session=True,
        )
        self.procs.append(proc)
        return Robot(proc, notify, log, self.endpoint)

    def start_sim_base(self) -> None:
        log = self.tmp / "sim_base.log"
        self.procs.append(
            subprocess.Popen(
                [
                    *CLI,
                    "run",
                    "--only",
                    "sim_base",
                    "--scene",
                    str(EXAMPLE_HOME),
                    "--connect",
                    self.endpoint,
                ],
                stdout=log.open("wb"),
                stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONPATH": str(ROOT)},
                cwd=ROOT,
                start_new_session=True,
            )
        )

    def start_caregiver(self, timeout_s: float) -> subprocess.Popen[str]:
        proc = subprocess.Popen(
            [sys.executable, "-c", CAREGIVER, self.endpoint, Keys().alert, str(timeout_s)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=self.tmp,  # nothing of the project on its path
            env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
        )
        self.procs.append(proc)
        return proc

    def client(self) -> zenoh.Session:
        session = open_session(ZenohSettings(mode="client", connect=(self.endpoint,)))
        self.sessions.append(session)
        return session

    def base_drives(self, timeout_s: float) -> bool:
        """Whether the sim base's odometry arrives within ``timeout_s`` (it starts slowly
        on a busy machine)."""
        odom = threading.Event()
        with self.client() as session:
            sub = session.declare_subscriber(Keys().base_odom, lambda _: odom.set())
            try:
                return odom.wait(timeout_s)
            finally:
                sub.undeclare()  # type: ignore[no-untyped-call]

    def close(self) -> None:
        for s in self.sessions:
            s.close()  # type: ignore[no-untyped-call]
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)


@pytest.fixture
def deployment(tmp_path: Path) -> Iterator[Deployment]:
    d = Deployment(tmp_path, free_port())
    try:
        yield d
    finally:
        d.close()


def hardware(home: Home, vlm_url: str) -> list[str]:
    """The drop-in's extra arguments: the stand-in hardware (no spaces: systemd splits words)."""
    return [
        "--set",
        f"microphone.device=wav:{home.files / 'drill.wav'}",
        "--set",
        "microphone.reopen_backoff_max_s=1.0",
        "--set",
        f"camera.device={home.files / 'camera.avi'}",
        "--set",
        f"vlm.base_url={vlm_url}",
        "--set",
        "vlm.timeout_s=5.0",
        "--set",
        "perception.direction.method=none",
    ]


class PoseWatch:
    """Where the base is, from its odometry (for the scripted VLM's answers)."""

    def __init__(self, session: zenoh.Session, home: Home) -> None:
        self.grid = grid_from_info(load_home_map(home.state / "map.json"))
        self.odom: Odometry | None = None
        self.rooms: list[str] = []
        self.sub = session.declare_subscriber(Keys().base_odom, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        self.odom = decode(Odometry, payload_bytes(sample))
        room = self.grid.room_at(self.odom.x, self.odom.y)
        if room and (not self.rooms or self.rooms[-1] != room):
            self.rooms.append(room)

    def room(self) -> str | None:
        return None if self.odom is None else self.grid.room_at(self.odom.x, self.odom.y)


def _play_fall(deployment: Deployment, robot: Robot, scene: Scene, home: Home) -> float:
    """Wait until the robot listens and its base drives, then 'plug in' the recording;
    when the thud plays. (A fall heard before any base answers is another story: the
    robot cannot search.)"""
    assert robot.notify.wait_for(lambda m: m == "READY=1", 90), robot.text()
    assert robot.notify.wait_for(lambda m: m == "STATUS=listening", 60), robot.text()
    assert deployment.base_drives(90), "the sim base sent no odometry"
    tmp = home.files / "drill.tmp.wav"
    write_wav(tmp, _fall_recording(scene, home), 16000)
    tmp.rename(home.files / "drill.wav")
    return time.monotonic() + 1.5


def _world_graph(session: zenoh.Session, timeout_s: float = 20.0) -> dict[str, Any]:
    """The P-DSG the world model holds, asked over Zenoh (retried while it comes up)."""
    request = json.dumps({"schema": "world_request/1", "op": "graph"}).encode()
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for reply in session.get(Keys().world_query, payload=request, timeout=2.0):
            if reply.ok is not None:
                doc: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
                return doc
    raise AssertionError("the world model did not answer")


def test_the_unit_runs_the_robot_composition_with_the_shipped_config() -> None:
    argv = unit_exec_start()
    assert argv[1:3] == ["run", "--service"]
    assert "--scene" not in argv and "--episode" not in argv and "--only" not in argv
    assert argv[argv.index("--config") + 1] == PREFIX + "config/robot.yaml"
    text = UNIT.read_text(encoding="utf-8")
    assert "Type=notify" in text and "StateDirectory=home-emergency" in text


def test_fall_heard_driven_to_verified_and_alerted_then_kept_across_a_restart(
    deployment: Deployment, home: Home, example_scene: Scene
) -> None:
    watches: list[PoseWatch] = []
    vlm = ScriptedVlmServer(
        responder=lambda: Behaviour(text=YES if watches and watches[0].room() == FALL_ROOM else NO)
    )
    with vlm:
        robot = deployment.start_robot(home.state, hardware(home, vlm.base_url))
        listener = deployment.client()  # retries until the robot listens
        watch = PoseWatch(listener, home)
        watches.append(watch)
        deployment.start_sim_base()
        caregiver = deployment.start_caregiver(timeout_s=240)
        assert caregiver.stdout is not None and caregiver.stdout.readline().strip() == "ready"
        _play_fall(deployment, robot, example_scene, home)
        line = caregiver.stdout.readline()
        assert line, f"no alert reached the caregiver\n{robot.text()[-3000:]}"
        alert = json.loads(line)
        assert alert["schema"] == "alert/1" and alert["kind"] == "emergency"
        assert alert["room"] == FALL_ROOM
        assert alert["image_jpeg_b64"] > 1000 and alert["image_magic"] == "ffd8ff"  # a JPEG
        assert watch.rooms[0] != FALL_ROOM and FALL_ROOM in watch.rooms, "the robot drove there"
        assert any(s.startswith("responding: heard Thump, thud") for s in robot.notify.statuses())
        assert robot.notify.wait_for(lambda m: m == "WATCHDOG=1", 10)
        assert robot.stop() == 0
        assert "STOPPING=1" in robot.notify.messages
        assert "Traceback" not in robot.text()
        with RoutineModel(home.state / "routine.sqlite", home.graph.room_ids) as routine:
            learned = routine.sightings()
        assert learned > 25, "the sightings of this incident went to the routine database"

        # A restart: the same P-DSG and routine, and `routine show` reads the running robot's.
        (home.files / "drill.wav").unlink()
        again = deployment.start_robot(home.state, hardware(home, vlm.base_url), "again")
        assert again.notify.wait_for(lambda m: m == "STATUS=listening", 90), again.text()
        listener.close()  # type: ignore[no-untyped-call]
        listener = deployment.client()
        graph = _world_graph(listener)
        assert len(graph["objects"]) == len(home.graph.objects) > 0
        shown = subprocess.run(
            [*CLI, "routine", "show", "--state-dir", str(home.state)],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
            env={**os.environ, "PYTHONPATH": str(ROOT)},
        )
        assert shown.returncode == 0, shown.stderr
        assert f"({learned} sightings learned" in shown.stdout
        assert again.stop() == 0
    listener.close()  # type: ignore[no-untyped-call]


def test_vlm_down_on_the_robot_raises_could_not_verify_within_60_s(
    deployment: Deployment, home: Home, example_scene: Scene
) -> None:
    robot = deployment.start_robot(home.state, hardware(home, f"http://127.0.0.1:{unused_port()}"))
    deployment.start_sim_base()
    caregiver = deployment.start_caregiver(timeout_s=180)
    assert caregiver.stdout is not None and caregiver.stdout.readline().strip() == "ready"
    thud = _play_fall(deployment, robot, example_scene, home)
    line = caregiver.stdout.readline()
    after = time.monotonic() - thud
    print(f"could-not-verify alert {after:.1f} s after the thud")  # the figure the docs quote
    assert line, f"no alert\n{robot.text()[-3000:]}"
    alert = json.loads(line)
    assert alert["kind"] == "could_not_verify"
    assert alert["reasoning"] == f"heard Thump, thud from the {FALL_ROOM}, could not verify"
    assert alert["image_magic"] == "ffd8ff", "the best view goes with it"
    assert after < 60.0
    text = robot.text()
    assert "VLM endpoint" in text and "not answering" in text
    assert robot.stop() == 0


def test_missing_pieces_give_one_line_and_a_health_state_each(
    deployment: Deployment, tmp_path: Path
) -> None:
    """No explored home, no microphone, no camera, no VLM, no base: the service is up,
    says what is missing, and waits."""
    state = tmp_path / "empty"
    state.mkdir()
    robot = deployment.start_robot(
        state,
        [
            "--set",
            "microphone.device=no-such-microphone",
            "--set",
            f"camera.device={tmp_path / 'no-such-camera.avi'}",
            "--set",
            f"vlm.base_url=http://127.0.0.1:{unused_port()}",
        ],
    )
    assert robot.notify.wait_for(lambda m: m == "READY=1", 90), robot.text()
    listener = deployment.client()
    health: dict[str, Health] = {}

    def on_health(sample: zenoh.Sample) -> None:
        h = decode(Health, payload_bytes(sample))
        health[h.component] = h

    sub = listener.declare_subscriber(Keys().health_all, on_health)
    waiting = robot.notify.wait_for(
        lambda m: m.startswith("STATUS=waiting for an explored home"), 30
    )
    assert waiting and "home-emergency explore" in waiting
    end = time.monotonic() + 15
    want = {"microphone", "camera", "vlm", "world_model"}
    while not want <= set(health) and time.monotonic() < end:
        time.sleep(0.1)
    assert want <= set(health), health
    assert health["microphone"].state == "deaf"
    assert health["camera"].state == "dead"
    assert health["vlm"].state == "degraded"
    assert health["world_model"].state == "dead"
    assert robot.stop() == 0
    text = robot.text()
    assert "Traceback" not in text
    for what in ("no microphone", "no camera", "VLM endpoint", "waiting for an explored home"):
        assert sum(what in line for line in text.splitlines()) == 1, (what, text)
    sub.undeclare()  # type: ignore[no-untyped-call]
    listener.close()  # type: ignore[no-untyped-call]
