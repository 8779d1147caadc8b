"""Latency and CPU cost of the live audio path: microphone → windows → classifier → event.

``python -m sim_backend.bench.latency`` plays a 4-mic recording rendered by the
simulator's acoustics (:func:`sim_backend.acoustics.render_at_robot`, the example
home) through a stand-in for ``sounddevice.InputStream`` paced in real time, into
the real :class:`~perception.microphone.MicrophoneBackend` and the
:class:`~perception.listen.ListenSkill` in stream mode, all on one embedded Zenoh
session, and reports:

- latency, per emergency kind, from the wall-clock instant the stand-in delivers the
  block holding the sound's last audible sample (its end) to the ``AudioEvent``
  arriving on ``keys.audio_event`` (also from its first sample, its onset): median
  and p90 over the trials. With 4 s windows at a 1 s hop the end-to-event time is
  the wait for the next hop boundary (0-1 s) plus one block and the processing;
  an alarm can be recognised before its last beep, which gives a negative figure;
- CPU: ``time.process_time`` over a run of everyday background sound, as percent of
  one core for the whole process (stand-in device, microphone worker, Zenoh,
  windowing, classification) and, separately, the classifier's own time per window.

:class:`PacedArrayDevice` is also what the end-to-end tests use as the sound card.
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from numpy.typing import NDArray

from interfaces.keys import Keys
from interfaces.messages import AudioEvent, Pose, decode
from interfaces.session import JSON, open_session, payload_bytes, safe_handler
from perception.classifier import ClassifierSettings, LabelScores, SoundClassifier, load_classifier
from perception.listen import AudioPipeline, DirectionSettings, ListenSkill
from perception.microphone import MicrophoneBackend, MicrophoneSettings
from perception.triggers import TriggerRules, TriggerSettings

RATE = 16000
# Audible end of a sound: its last sample within this many dB of the peak.
END_DB = 40.0


# --- a sound card made of an array ---------------------------------------------------


class PacedArrayDevice:
    """Plays a (frames, channels) float32 array through streams shaped like ``sounddevice``'s.

    Each block goes to the callback when its last sample would have been captured
    (real-time pacing on the wall clock). The play position belongs to the device,
    not the stream: a stream reopened after :meth:`vanish` / :meth:`restore`
    continues where the last one stopped (what played while unplugged is lost to
    the robot, as it would be). After the last sample the device falls silent (zeros)
    unless ``loop``. ``delivered`` logs (end sample, ``time.perf_counter()``,
    ``time.time()``) for every block handed over.
    """

    def __init__(self, source: NDArray[np.float32], loop: bool = False) -> None:
        if source.ndim != 2:
            raise ValueError(f"source: expected shape (frames, channels), got {source.shape}")
        self.source = np.ascontiguousarray(source, dtype=np.float32)
        self.loop = loop
        self.present = threading.Event()
        self.present.set()
        self.finished = threading.Event()  # the last sample of the source was delivered
        self.opened = 0
        self.delivered: list[tuple[int, float, float]] = []
        self._pos = 0
        self._lock = threading.Lock()

    def vanish(self) -> None:
        """Unplug: running streams stop calling back, opening one fails."""
        self.present.clear()

    def restore(self) -> None:
        self.present.set()

    def factory(self) -> Callable[..., PacedStream]:
        """A stand-in for ``sounddevice.InputStream`` (for ``MicrophoneBackend``)."""

        def make(**kwargs: Any) -> PacedStream:
            if not self.present.is_set():
                raise RuntimeError("Error querying device: device unavailable")
            self.opened += 1
            return PacedStream(self, **kwargs)

        return make

    def next_block(self, frames: int, channels: int) -> NDArray[np.float32]:
        with self._lock:
            n = self.source.shape[0]
            if self.loop:
                idx = np.arange(self._pos, self._pos + frames) % n
                block = self.source[idx]
            else:
                block = np.zeros((frames, self.source.shape[1]), dtype=np.float32)
                part = self.source[self._pos : self._pos + frames]
                block[: part.shape[0]] = part
            self._pos += frames
            self.delivered.append((self._pos, time.perf_counter(), time.time()))
            if self._pos >= n:
                self.finished.set()
        out: NDArray[np.float32] = block[:, :channels]
        return out

    def delivery_time(self, sample: int) -> float | None:
        """``perf_counter`` time at which sample index ``sample`` reached the callback."""
        with self._lock:
            for end, t, _ in self.delivered:
                if end > sample:
                    return t
        return None

    def stream_clock_origin(self) -> float:
        """The microphone's timestamp (``time.time``) of sample 0 of the source.

        Valid while no block was lost (no vanish): the microphone stamps frames by
        sample count from the first block's arrival.
        """
        with self._lock:
            end, _, wall = self.delivered[0]
        return wall - end / RATE


class PacedStream:
    """One open stream of a :class:`PacedArrayDevice` (the ``sounddevice.InputStream`` API used)."""

    def __init__(
        self,
        owner: PacedArrayDevice,
        *,
        samplerate: float,
        channels: int,
        dtype: str,
        blocksize: int,
        callback: Callable[..., None],
        **_extra: Any,
    ) -> None:
        if dtype != "float32":
            raise ValueError(f"dtype: the stand-in delivers float32, asked for {dtype}")
        self.device = owner
        self.samplerate = samplerate
        self.channels = channels
        self.blocksize = blocksize
        self.callback = callback
        self.active = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name="paced-stream", daemon=True)

    def _play(self) -> None:
        period = self.blocksize / self.samplerate
        next_t = time.perf_counter() + period
        while not self._stop.is_set() and self.device.present.is_set():
            # Real-time pacing of the simulated sound card: a block exists once captured.
            self._stop.wait(max(0.0, next_t - time.perf_counter()))
            if self._stop.is_set() or not self.device.present.is_set():
                break
            block = self.device.next_block(self.blocksize, self.channels)
            self.callback(block, self.blocksize, None, 0)
            next_t += period

    def start(self) -> None:
        self.active = True
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()


# --- the live path on one session ------------------------------------------------------


class TimedClassifier:
    """Wraps a classifier to record the CPU time of each call (this thread only)."""

    def __init__(self, inner: SoundClassifier) -> None:
        self.inner = inner
        self.name = inner.name
        self.cpu_s: list[float] = []

    def classify(self, window: NDArray[np.float32], rate: int) -> LabelScores:
        t0 = time.thread_time()
        try:
            return self.inner.classify(window, rate)
        finally:
            self.cpu_s.append(time.thread_time() - t0)


@dataclass
class LivePath:
    """A microphone and a stream-mode listen skill on one session, and the events they give."""

    session: zenoh.Session
    keys: Keys
    device: PacedArrayDevice
    mic: MicrophoneBackend
    listen: ListenSkill
    classifier: TimedClassifier
    events: list[tuple[float, AudioEvent]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    _subs: list[Any] = field(default_factory=list)
    _pose_pub: Any = None

    @classmethod
    def start(
        cls,
        session: zenoh.Session,
        keys: Keys,
        device: PacedArrayDevice,
        robot_pose: tuple[float, float, float] | None,
        mic_settings: MicrophoneSettings | None = None,
        direction: DirectionSettings | None = None,
        classifier: ClassifierSettings | None = None,
        triggers: TriggerSettings | None = None,
    ) -> LivePath:
        inner = load_classifier(classifier or ClassifierSettings())
        timed = TimedClassifier(inner)
        direction = direction or DirectionSettings(method="gcc_phat")
        pipeline = AudioPipeline(timed, TriggerRules(triggers or TriggerSettings()), direction)
        listen = ListenSkill(session, keys, pipeline, None, mode="stream")
        mic = MicrophoneBackend(
            mic_settings or MicrophoneSettings(rate=RATE, channels=device.source.shape[1]),
            session,
            keys,
            stream_factory=device.factory(),
        )
        path = cls(session, keys, device, mic, listen, timed)
        path._subs.append(
            session.declare_subscriber(
                keys.audio_event,
                safe_handler(_decode_event, path._on_event, "bench"),
            )
        )
        if robot_pose is not None:
            # The robot's localisation publishes its pose; one message will do for a still robot.
            path._pose_pub = session.declare_publisher(keys.pose, encoding=JSON)
            x, y, yaw = robot_pose
            path._pose_pub.put(Pose(x=x, y=y, yaw=yaw, t=time.time()).encode())
        mic.start()
        return path

    def _on_event(self, event: AudioEvent) -> None:
        with self.lock:
            self.events.append((time.perf_counter(), event))

    def received(self) -> list[tuple[float, AudioEvent]]:
        with self.lock:
            return list(self.events)

    def close(self) -> None:
        self.mic.close()
        self.listen.close()
        for sub in self._subs:
            sub.undeclare()
        if self._pose_pub is not None:
            self._pose_pub.undeclare()


def _decode_event(sample: zenoh.Sample) -> AudioEvent:
    return decode(AudioEvent, payload_bytes(sample))


def wait_for(pred: Callable[[], bool], timeout: float, poll_s: float = 0.02) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` seconds pass; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)  # polling with a deadline, not synchronisation by sleep
    return pred()


# --- rendering a timeline --------------------------------------------------------------


@dataclass(frozen=True)
class Placed:
    """One sound in a rendered timeline: where, when, and its samples' span at the robot."""

    kind: str
    position: tuple[float, float]
    onset: int  # first sample at the robot (index into the recording)
    end: int  # last audible sample at the robot
    bearing: float  # world-frame direction it arrives from (rad)


def audible_span(signal: NDArray[np.floating[Any]], drop_db: float = END_DB) -> tuple[int, int]:
    """First and last sample within ``drop_db`` of the signal's peak."""
    mag = np.abs(np.asarray(signal, dtype=np.float64))
    loud = np.flatnonzero(mag >= mag.max() * 10.0 ** (-drop_db / 20.0))
    return int(loud[0]), int(loud[-1])


def render_timeline(
    scene: Any,
    robot_pose: tuple[float, float, float],
    sounds: Sequence[tuple[str, tuple[float, float], float]],
    duration_s: float,
    rng: np.random.Generator,
    background: Sequence[Any] = (),
) -> tuple[NDArray[np.float32], list[Placed]]:
    """Render ``(kind, position, t0)`` sounds (and ``background`` Emissions) at the robot's mics."""
    from sim_backend import acoustics
    from sim_backend.sound_sources import render_source

    model = acoustics.AcousticModel(rate=RATE)
    sources: list[Any] = list(background)
    placed: list[Placed] = []
    for kind, pos, t0 in sounds:
        sig = render_source(kind, RATE, rng)
        sources.append(acoustics.Emission(sig, pos, t0, label=kind))
        prop = acoustics.propagate(model, scene, pos, (robot_pose[0], robot_pose[1]))
        first, last = audible_span(sig)
        base = (t0 + prop.delay_s) * RATE
        placed.append(
            Placed(kind, pos, int(base + first), int(math.ceil(base + last)), prop.bearing)
        )
    pcm = model.render_at_robot(scene, None, sources, robot_pose, (0.0, duration_s), rng)
    return pcm, placed


# --- the benchmark ---------------------------------------------------------------------

EXPECTED_CLASS = {"person_fall": "fall", "smoke_alarm_t3": "fire", "low_freq_alarm_520": "fire"}


@dataclass(frozen=True)
class BenchSettings:
    trials: int = 10  # per kind
    kinds: tuple[str, ...] = ("person_fall", "smoke_alarm_t3")
    rooms: tuple[str, ...] = ("living_room", "kitchen", "hallway")
    robot_pose: tuple[float, float, float] = (2.0, 2.5, 0.4)
    lead_s: float = 4.5  # the first window needs 4 s of audio
    spacing_s: float = 7.0  # between onsets: past the debounce and the windows still hearing it
    cpu_s: float = 20.0
    cpu_spans: int = 4  # the CPU run is cut into spans; the median span is reported
    distractors_per_minute: float = 6.0
    debounce_s: float = TriggerSettings().debounce_s
    seed: int = 0

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials: expected >= 1, got {self.trials}")
        unknown = [k for k in self.kinds if k not in EXPECTED_CLASS]
        if unknown or not self.kinds:
            raise ValueError(f"kinds: expected some of {sorted(EXPECTED_CLASS)}, got {self.kinds}")
        if self.lead_s < 4.0:
            raise ValueError(f"lead_s: expected >= 4 s (one window), got {self.lead_s}")
        if self.spacing_s < 6.0:
            raise ValueError(f"spacing_s: expected >= 6 s, got {self.spacing_s}")
        if self.cpu_s <= 0:
            raise ValueError(f"cpu_s: expected > 0, got {self.cpu_s}")
        if self.cpu_spans < 1:
            raise ValueError(f"cpu_spans: expected >= 1, got {self.cpu_spans}")


@dataclass(frozen=True)
class TrialResult:
    kind: str
    room: str
    detected: bool  # an event of the expected class from a window hearing the sound
    from_end_s: float | None
    from_onset_s: float | None
    direction_error_deg: float | None
    direction_sigma_deg: float | None = None

    @property
    def direction_within_2sigma(self) -> bool:
        if self.direction_error_deg is None or self.direction_sigma_deg is None:
            return False
        return self.direction_error_deg <= 2.0 * self.direction_sigma_deg


def _first_event(
    events: list[tuple[float, AudioEvent]], p: Placed, origin: float
) -> tuple[float, AudioEvent] | None:
    """The first event of ``p``'s class whose window holds part of ``p``."""
    for received, ev in events:
        w0 = (ev.window_start - origin) * RATE
        w1 = (ev.t - origin) * RATE
        if w1 >= p.onset and w0 <= p.end and ev.emergency_class == EXPECTED_CLASS[p.kind]:
            return received, ev
    return None


def run_latency(
    settings: BenchSettings, scene: Any, session: zenoh.Session
) -> tuple[list[TrialResult], list[str]]:
    """Trial results, and how many other events came (repeats, wrong class, false triggers)."""
    from sim_backend.acoustics import random_point_in_room

    rng = np.random.default_rng(settings.seed)
    plan: list[tuple[str, str, tuple[float, float], float]] = []
    t = settings.lead_s
    for i in range(settings.trials * len(settings.kinds)):
        kind = settings.kinds[i % len(settings.kinds)]
        room = settings.rooms[int(rng.integers(len(settings.rooms)))]
        pos = random_point_in_room(scene, room, rng, margin=0.5)
        # A random phase against the 1 s hop grid, so latency samples the whole hop.
        t0 = t + float(rng.uniform(0.0, 1.0))
        plan.append((kind, room, pos, t0))
        t += settings.spacing_s
    duration = t + 1.0
    pcm, placed = render_timeline(
        scene, settings.robot_pose, [(k, p, t0) for k, _, p, t0 in plan], duration, rng
    )
    device = PacedArrayDevice(pcm)
    keys = Keys(robot_id="bench-latency")
    triggers = TriggerSettings(debounce_s=settings.debounce_s)
    path = LivePath.start(session, keys, device, settings.robot_pose, triggers=triggers)
    try:
        wait_for(device.finished.is_set, timeout=duration + 10.0, poll_s=0.1)
        # The windows still to come after the last sample: at most one hop plus processing.
        last = path.listen.pipeline.windows
        wait_for(lambda: path.listen.pipeline.windows > last, timeout=3.0)
        events = path.received()
        origin = device.stream_clock_origin()
    finally:
        path.close()
    results = []
    matched: set[int] = set()
    for (kind, room, _, _), p in zip(plan, placed, strict=True):
        hit = _first_event(events, p, origin)
        if hit is None:
            results.append(TrialResult(kind, room, False, None, None, None))
            continue
        received, ev = hit
        matched.add(id(ev))
        t_end = device.delivery_time(p.end)
        t_onset = device.delivery_time(p.onset)
        err = sigma = None
        if ev.direction is not None:
            err = abs(math.degrees(math.remainder(ev.direction - p.bearing, 2 * math.pi)))
        if ev.direction_sigma is not None:
            sigma = math.degrees(ev.direction_sigma)
        results.append(
            TrialResult(
                kind,
                room,
                True,
                None if t_end is None else received - t_end,
                None if t_onset is None else received - t_onset,
                err,
                sigma,
            )
        )
    others = [
        f"{ev.emergency_class}/{ev.label} ({ev.score:.2f}) window "
        f"{ev.window_start - origin:.1f}-{ev.t - origin:.1f} s"
        for _, ev in events
        if id(ev) not in matched
    ]
    return results, others


@dataclass(frozen=True)
class CpuResult:
    seconds: float
    # Percent of one core for the whole process, one figure per span (median reported).
    process_cpu_pct: list[float]  # with the live path running
    stand_in_cpu_pct: list[float]  # the stand-in sound card alone (no consumer)
    windows: int
    classify_ms_median: float
    classify_cpu_pct: float  # of one core
    events: int  # triggers on the background (distractors only: false alarms)


def _process_cpu_pct(seconds: float, spans: int) -> list[float]:
    """Percent of one core this process uses (all threads) in each of ``spans`` equal spans."""
    out = []
    for _ in range(spans):
        cpu0, wall0 = time.process_time(), time.perf_counter()
        threading.Event().wait(seconds / spans)  # a measuring span, idle on purpose
        out.append(100.0 * (time.process_time() - cpu0) / (time.perf_counter() - wall0))
    return out


def run_cpu(settings: BenchSettings, scene: Any, session: zenoh.Session) -> CpuResult:
    from sim_backend.acoustics import schedule_distractors

    rng = np.random.default_rng(settings.seed + 1)
    # One extra window's worth so the measured span is all steady state.
    duration = settings.cpu_s + 5.0
    background = schedule_distractors(
        scene, duration, rng, per_minute=settings.distractors_per_minute
    )
    pcm, _ = render_timeline(scene, settings.robot_pose, [], duration, rng, background)

    # The stand-in's own cost (a thread copying blocks), to tell it apart from the path's.
    idle = PacedArrayDevice(pcm)
    stream = idle.factory()(
        samplerate=RATE,
        channels=pcm.shape[1],
        dtype="float32",
        blocksize=MicrophoneSettings().blocksize,
        callback=lambda *_: None,
    )
    stream.start()
    try:
        stand_in = _process_cpu_pct(min(settings.cpu_s, 10.0), settings.cpu_spans)
    finally:
        stream.close()

    device = PacedArrayDevice(pcm)
    path = LivePath.start(session, Keys(robot_id="bench-cpu"), device, settings.robot_pose)
    try:
        # Skip the first window (allocation, caches), then measure.
        wait_for(lambda: path.listen.pipeline.windows >= 1, timeout=10.0)
        n0 = len(path.classifier.cpu_s)
        wall0 = time.perf_counter()
        total = _process_cpu_pct(settings.cpu_s, settings.cpu_spans)
        wall = time.perf_counter() - wall0
        calls = path.classifier.cpu_s[n0:]
        events = len(path.received())
    finally:
        path.close()
    return CpuResult(
        wall,
        total,
        stand_in,
        len(calls),
        1000.0 * float(np.median(calls)) if calls else math.nan,
        100.0 * float(np.sum(calls)) / wall,
        events,
    )


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _spread(xs: list[float]) -> str:
    """Median (min–max) of per-span figures."""
    return f"{float(np.median(xs)):.2f} ({min(xs):.2f}–{max(xs):.2f})"


def _q(xs: list[float], p: float) -> float | None:
    return float(np.percentile(xs, p)) if xs else None


def summarise(
    results: list[TrialResult], others: list[str], cpu: CpuResult | None, robot_room: str = ""
) -> str:
    lines: list[str] = []
    if results:
        lines += [
            "| kind | trials | detected | end→event median s | p90 s | onset→event median s "
            "| p90 s | direction error median ° (robot's room / others) | error within 2σ |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
    for kind in dict.fromkeys(r.kind for r in results):
        rs = [r for r in results if r.kind == kind]
        hit = [r for r in rs if r.detected]
        end = [r.from_end_s for r in hit if r.from_end_s is not None]
        onset = [r.from_onset_s for r in hit if r.from_onset_s is not None]
        same = [r.direction_error_deg for r in hit if r.room == robot_room]
        other = [r.direction_error_deg for r in hit if r.room != robot_room]
        covered = [r.direction_within_2sigma for r in hit if r.direction_error_deg is not None]
        lines.append(
            f"| {kind} | {len(rs)} | {len(hit)} | {_fmt(_q(end, 50))} | {_fmt(_q(end, 90))} | "
            f"{_fmt(_q(onset, 50))} | {_fmt(_q(onset, 90))} | "
            f"{_fmt(_q([e for e in same if e is not None], 50), 0)} (n={len(same)}) / "
            f"{_fmt(_q([e for e in other if e is not None], 50), 0)} (n={len(other)}) | "
            f"{sum(covered)}/{len(covered)} |"
        )
    if results:
        lines.append(f"\nOther events during the trials (repeats, wrong class): {len(others)}")
        lines += [f"- {o}" for o in others]
    if cpu is not None:
        total, stand_in = _spread(cpu.process_cpu_pct), _spread(cpu.stand_in_cpu_pct)
        path = float(np.median(cpu.process_cpu_pct)) - float(np.median(cpu.stand_in_cpu_pct))
        lines += [
            "",
            "| always-on path, background audio | value |",
            "| --- | --- |",
            f"| measured | {cpu.seconds:.1f} s in {len(cpu.process_cpu_pct)} spans |",
            "| process CPU, live path running (stand-in card, mic worker, Zenoh, windows, "
            f"classifier) | {total} % of a core |",
            f"| process CPU, stand-in card alone | {stand_in} % of a core |",
            f"| the path (difference of medians) | {path:.2f} % of a core |",
            f"| classifier per 4 s window (median) | {cpu.classify_ms_median:.1f} ms |",
            f"| classifier alone | {cpu.classify_cpu_pct:.2f} % of a core "
            f"({cpu.windows} windows) |",
            f"| triggers on the background (false alarms) | {cpu.events} |",
        ]
    return "\n".join(lines).strip()


def trial_lines(results: list[TrialResult]) -> str:
    rows = ["kind room detected end→event_s onset→event_s direction_error_deg sigma_deg"]
    for r in results:
        rows.append(
            f"{r.kind} {r.room} {r.detected} {_fmt(r.from_end_s)} {_fmt(r.from_onset_s)} "
            f"{_fmt(r.direction_error_deg, 0)} {_fmt(r.direction_sigma_deg, 0)}"
        )
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sim_backend.bench.latency",
        description="Latency (sound end → AudioEvent) and CPU cost of the live audio path.",
    )
    ap.add_argument("--trials", type=int, default=BenchSettings.trials, help="trials per kind")
    ap.add_argument("--cpu-seconds", type=float, default=BenchSettings.cpu_s)
    ap.add_argument("--seed", type=int, default=BenchSettings.seed)
    ap.add_argument(
        "--debounce", type=float, default=BenchSettings.debounce_s, help="triggers.debounce_s"
    )
    ap.add_argument("--no-cpu", action="store_true", help="skip the CPU run")
    ap.add_argument("--no-latency", action="store_true", help="skip the latency trials")
    ap.add_argument("-v", "--verbose", action="store_true", help="also list every trial")
    args = ap.parse_args(argv)
    settings = BenchSettings(
        trials=args.trials, cpu_s=args.cpu_seconds, seed=args.seed, debounce_s=args.debounce
    )

    import sim_backend
    from sim_backend.scene import load_scene

    scene = load_scene(Path(sim_backend.__file__).parent / "homes" / "example_home.json")
    session = open_session()
    try:
        results, others = ([], []) if args.no_latency else run_latency(settings, scene, session)
        cpu = None if args.no_cpu else run_cpu(settings, scene, session)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    if args.verbose:
        print(trial_lines(results), end="\n\n")
    robot_room = scene.room_at(*settings.robot_pose[:2]) or ""
    print(summarise(results, others, cpu, robot_room))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
