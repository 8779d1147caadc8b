"""The live audio path end to end over one embedded Zenoh session.

A 4-mic recording rendered by the simulator's acoustics in the example home is
played in real time through a stand-in sound card into the real MicrophoneBackend;
the ListenSkill in stream mode windows and classifies it and publishes AudioEvents,
with a GCC-PHAT direction turned into the world frame by the pose on ``state/pose``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
import zenoh

from interfaces.keys import Keys
from interfaces.messages import AudioEvent, Health, decode
from interfaces.session import open_session, payload_bytes
from perception.microphone import MicrophoneSettings
from sim_backend.bench.latency import LivePath, PacedArrayDevice, Placed, render_timeline, wait_for
from sim_backend.scene import Scene
from sim_backend.sound_sources import noise_floor

RATE = 16000
ROBOT = (2.0, 2.5, 0.4)  # living room, turned 23° to the left
FALL_LABELS = {"Thump, thud", "Thunk"}
FIRE_LABELS = {"Smoke detector, smoke alarm", "Fire alarm"}


@dataclass
class Played:
    path: LivePath
    placed: list[Placed]
    events: list[AudioEvent]
    windows: int


def _play(
    session: zenoh.Session,
    scene: Scene,
    robot_id: str,
    sounds: list[tuple[str, tuple[float, float], float]],
    seconds: float,
    seed: int,
) -> tuple[LivePath, list[Placed], int]:
    pcm, placed = render_timeline(scene, ROBOT, sounds, seconds, np.random.default_rng(seed))
    path = LivePath.start(session, Keys(robot_id=robot_id), PacedArrayDevice(pcm), ROBOT)
    # Windows end at 4, 5, ... s: the last one that ends inside the recording.
    return path, placed, int(seconds) - 3


@pytest.fixture(scope="module")
def played(example_scene: Scene) -> Iterator[dict[str, Played]]:
    """Two robots' live paths at once (one session, two robot ids), each recording played once."""
    session = open_session()
    runs = {
        # A fall 1.7 m away in the robot's room, then a smoke alarm in the kitchen,
        # heard through the living-room/kitchen door.
        "emergencies": _play(
            session,
            example_scene,
            "e2e-emergency",
            [("person_fall", (3.5, 1.0), 2.8), ("smoke_alarm_t3", (1.0, 8.0), 4.2)],
            8.5,
            seed=1,
        ),
        # Someone talking, a door slamming, then the TV.
        "everyday": _play(
            session,
            example_scene,
            "e2e-everyday",
            [("speech", (3.5, 1.0), 0.3), ("door_slam", (3.0, 4.0), 4.3), ("tv", (0.5, 4.0), 4.6)],
            8.0,
            seed=2,
        ),
    }
    out = {}
    try:
        for name, (path, placed, n_windows) in runs.items():

            def done(p: LivePath = path, n: int = n_windows) -> bool:
                return p.listen.pipeline.windows >= n

            assert wait_for(done, 20.0), (
                f"{name}: the listen skill classified {path.listen.pipeline.windows} windows"
            )
            out[name] = Played(
                path, placed, [ev for _, ev in path.received()], path.listen.pipeline.windows
            )
        yield out
    finally:
        for path, _, _ in runs.values():
            path.close()
        session.close()  # type: ignore[no-untyped-call]


def _angle_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2.0 * math.pi))


def _in_window(ev: AudioEvent, path: LivePath, p: Placed) -> bool:
    origin = path.device.stream_clock_origin()
    return ev.window_start <= origin + p.onset / RATE and origin + p.end / RATE <= ev.t + 1e-3


def test_fall_gives_one_falls_event_with_a_world_frame_direction(
    played: dict[str, Played],
) -> None:
    run = played["emergencies"]
    falls = [ev for ev in run.events if ev.emergency_class == "fall"]
    assert len(falls) == 1, [(e.emergency_class, e.label) for e in run.events]
    ev = falls[0]
    fall = run.placed[0]
    assert ev.label in FALL_LABELS
    assert _in_window(ev, run.path, fall)
    # The microphone's frames carry no pose: the one on state/pose reached the event.
    assert ev.robot_pose is not None
    assert (ev.robot_pose.x, ev.robot_pose.y, ev.robot_pose.yaw) == pytest.approx(ROBOT)
    assert ev.direction is not None and ev.direction_sigma is not None
    error = _angle_error(ev.direction, fall.bearing)
    assert error <= max(2.0 * ev.direction_sigma, math.radians(10.0))
    assert error < math.radians(45.0)


def test_smoke_alarm_gives_a_fires_event_with_a_direction(played: dict[str, Played]) -> None:
    run = played["emergencies"]
    fires = [ev for ev in run.events if ev.emergency_class == "fire"]
    assert fires, [(e.emergency_class, e.label) for e in run.events]
    ev = fires[0]
    assert ev.label in FIRE_LABELS and ev.score >= 0.5
    assert ev.window_start <= run.path.device.stream_clock_origin() + run.placed[1].end / RATE
    # The first window to recognise it holds two beeps heard through a doorway: the
    # estimate can be poor (a 3.1 kHz tone is spatially aliased on a 5 cm array), but
    # the spread it reports must own up to that.
    assert ev.direction is not None and ev.direction_sigma is not None
    assert _angle_error(ev.direction, run.placed[1].bearing) <= 2.0 * ev.direction_sigma


def test_speech_tv_and_a_door_slam_raise_no_event(played: dict[str, Played]) -> None:
    run = played["everyday"]
    assert run.windows >= 5  # every sound was heard in full by some window
    assert run.events == [], [(e.emergency_class, e.label, e.score) for e in run.events]


def test_nan_blocks_and_a_vanished_device_are_reported_and_the_path_recovers(
    example_scene: Scene,
) -> None:
    rng = np.random.default_rng(3)
    pcm, placed = render_timeline(
        example_scene, ROBOT, [("person_fall", (3.5, 1.0), 2.6)], 8.0, rng
    )
    pcm[int(0.2 * RATE) : int(0.45 * RATE), 1] = np.nan
    device = PacedArrayDevice(pcm)
    settings = MicrophoneSettings(
        rate=RATE,
        channels=4,
        stall_timeout_s=0.3,
        reopen_backoff_s=0.05,
        reopen_backoff_max_s=0.2,
        health_period_s=0.2,
    )
    keys = Keys(robot_id="e2e-faults")
    health: list[Health] = []
    lock = threading.Lock()

    def on_health(sample: zenoh.Sample) -> None:
        with lock:
            health.append(decode(Health, payload_bytes(sample)))

    def latest(state: str) -> bool:
        with lock:
            return bool(health) and health[-1].state == state

    session = open_session()
    sub = session.declare_subscriber(keys.health("microphone"), on_health)
    path = LivePath.start(session, keys, device, ROBOT, mic_settings=settings)
    try:
        assert wait_for(lambda: latest("degraded"), 5.0)
        with lock:
            assert "non-finite" in health[-1].message
        device.vanish()
        assert wait_for(lambda: latest("deaf"), 5.0)
        device.restore()
        assert wait_for(lambda: latest("ok"), 5.0)
        # The fall plays after the device came back: the path still turns it into an event.
        assert wait_for(
            lambda: any(ev.emergency_class == "fall" for _, ev in path.received()), 8.0
        ), [(e.emergency_class, e.label) for _, e in path.received()]
    finally:
        path.close()
        sub.undeclare()  # type: ignore[no-untyped-call]
        session.close()  # type: ignore[no-untyped-call]
    assert device.opened >= 2
    with lock:
        counters = health[-1].counters
    assert counters["nonfinite_samples"] >= 1 and counters["stalls"] >= 1
    assert path.listen.dropped.dropped == 0  # the microphone zeroed the NaN, nothing was lost


def test_the_stand_in_stream_is_paced_in_real_time() -> None:
    # The latency figures rest on this: blocks reach the callback at the rate of capture.
    src = noise_floor(RATE, 1.0, -40.0, np.random.default_rng(0))[:, None].repeat(2, 1)
    device = PacedArrayDevice(src)
    sizes: list[int] = []
    stream = device.factory()(
        samplerate=RATE,
        channels=2,
        dtype="float32",
        blocksize=1024,
        device=None,
        callback=lambda block, frames, t, status: sizes.append(block.shape[0]),
    )
    stream.start()
    try:
        assert wait_for(device.finished.is_set, 5.0)
    finally:
        stream.close()
    t_first = device.delivered[0][1]
    t_last = device.delivery_time(src.shape[0] - 1)
    assert t_last is not None
    # 1 s in 16 blocks of 64 ms: the block with the last sample comes 15 blocks after the first.
    assert t_last - t_first == pytest.approx(15 * 1024 / RATE, abs=0.1)
    assert set(sizes) == {1024}
    np.testing.assert_array_equal(device.next_block(4, 2), np.zeros((4, 2), np.float32))
