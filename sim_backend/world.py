"""The simulated robot in its home during one episode.

Discrete actions as in the research (turn 15° left/right, forward 0.15 m,
collect audio); a move into an obstacle is refused and counted as a
collision; the step budget ends the episode. The world also keeps what the
metrics need: the trajectory, the path length, and the first step at which the
sound source was in view (AudioGoal success with oracle stopping).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from interfaces.angles import wrap
from interfaces.messages import (
    AudioFrameHeader,
    EmergencyClass,
    ErrorCode,
    ImageHeader,
    Pose,
    StepReply,
    new_epoch,
)
from sim_backend import acoustics, camera
from sim_backend.episode import Episode
from sim_backend.raster import rasterize
from sim_backend.scene import Scene
from sim_backend.sound_sources import DEFAULT_DURATION, render_source
from world_model.maps import GridMap

# Decoys: things a VLM may mistake for an emergency, and which emergency.
DECOYS: dict[str, EmergencyClass] = {
    "clothes_pile": EmergencyClass.FALL,
    "candle": EmergencyClass.FIRE,
    "tv": EmergencyClass.FIRE,
    "fireplace": EmergencyClass.FIRE,
}
ALARM_SOUNDS = ("smoke_alarm_t3", "co_alarm_t4", "low_freq_alarm_520")
DIRECTION_MODES = ("exact", "noisy", "estimated")
# Concentration of the von Mises error on the pseudo-truth direction: fitted to the
# SRP-PHAT error on rendered audio in the benchmark's homes (docs/benchmark.md).
DIRECTION_KAPPA = 0.74


@dataclass(frozen=True)
class VerifierModel:
    """Error model of the simulated VLM; fixed for the benchmark.

    A real emergency in a good view (at least ``good_fraction`` of the frame,
    within ``good_distance``, unoccluded) is missed with ``p_miss_base``; the miss
    rate rises as the view gets smaller, farther or more hidden. A decoy's "yes"
    is a property of the object seen from a side: views within ``same_side_rad``
    of bearing and ``same_range_m`` of distance from one already judged get the same
    verdict; a clearly different side or a much closer view is a fresh draw
    (``p_decoy`` the first time, ``p_decoy_fresh`` after that). With nothing
    there, ``p_false_other`` a call.
    """

    p_miss_base: float = 0.04
    good_fraction: float = 0.04
    good_distance: float = 3.0
    p_miss_per_m: float = 0.10
    p_miss_occluded: float = 0.5
    p_decoy: float = 0.03
    p_decoy_fresh: float = 0.02
    same_side_rad: float = math.pi / 4
    same_range_m: float = 1.0
    p_false_other: float = 0.002

    def p_miss(self, fraction: float, distance: float, occluded: float) -> float:
        p = self.p_miss_base
        p += (1.0 - self.p_miss_base) * 0.8 * max(0.0, 1.0 - fraction / self.good_fraction)
        p += self.p_miss_per_m * max(0.0, distance - self.good_distance)
        p += self.p_miss_occluded * occluded
        return float(min(0.95, max(self.p_miss_base, p)))


@dataclass(frozen=True)
class SimSettings:
    step_dt: float = 0.5
    turn_deg: float = 15.0
    forward_m: float = 0.15
    robot_radius: float = 0.25
    map_resolution: float = 0.05
    audio_rate: int = 16000
    listen_window_s: float = 4.0
    hfov_deg: float = 90.0
    image_width: int = 160
    image_height: int = 120
    # What the verifier can see at all (a glimpse) ...
    view_max_distance: float = 5.0
    view_min_fraction: float = 0.01
    # ... and the good view that AudioGoal success requires.
    success_max_distance: float = 3.0
    success_min_fraction: float = 0.04
    verifier: VerifierModel = field(default_factory=VerifierModel)
    # The direction the audio header carries: "exact" (the pseudo-truth), "noisy"
    # (the pseudo-truth plus a von Mises error of concentration direction_kappa, as
    # the rendered audio's SRP-PHAT error), or "estimated" (SRP-PHAT on the window).
    # The demo and `run` give the research's pseudo-truth; `bench` adds the noise
    # by default (its --direction).
    direction: str = "exact"
    direction_kappa: float = DIRECTION_KAPPA

    def __post_init__(self) -> None:
        if self.direction not in DIRECTION_MODES:
            modes = ", ".join(DIRECTION_MODES)
            raise ValueError(f"direction: expected one of {modes}, got {self.direction!r}")
        if not self.direction_kappa > 0:
            raise ValueError(f"direction_kappa: expected > 0, got {self.direction_kappa}")
        if self.step_dt <= 0:
            raise ValueError(f"step_dt: expected > 0 s, got {self.step_dt}")
        if not 1.0 <= self.turn_deg <= 90.0:
            raise ValueError(f"turn_deg: expected 1–90, got {self.turn_deg}")
        if not 0.01 <= self.forward_m <= 1.0:
            raise ValueError(f"forward_m: expected 0.01–1 m, got {self.forward_m}")


@dataclass
class ViewVerdict:
    emergency: bool
    emergency_class: EmergencyClass | None
    confidence: float
    reasoning: str
    source_visible: bool
    # Where on the floor the flagged thing is, as a VLM's box would place it (its
    # column and ground contact row): the same for every agent; None for a "no" or
    # a "yes" about nothing in particular.
    where: tuple[float, float] | None = None


def _unit(*parts: object) -> float:
    """A deterministic uniform draw in [0, 1) from the given parts."""
    h = hashlib.blake2b(repr(parts).encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


class SimWorld:
    """One episode: the robot's state, the sound, the camera and the verifier."""

    def __init__(
        self,
        scene: Scene,
        episode: Episode,
        settings: SimSettings | None = None,
        grid: GridMap | None = None,
    ) -> None:
        self.scene = scene
        self.episode = episode
        self.settings = settings or SimSettings()
        self.grid = grid if grid is not None else rasterize(scene, self.settings.map_resolution)
        self._free = self.grid.free_for(self.settings.robot_radius)
        self.camera = camera.CameraModel(
            width=self.settings.image_width,
            height=self.settings.image_height,
            hfov_deg=self.settings.hfov_deg,
        )
        self._coarse_camera = camera.coarse_model(self.camera)
        x, y, yaw = episode.start
        if not self.grid.is_free(x, y, self.settings.robot_radius):
            raise ValueError(
                f"episode {episode.id}: start ({x:.2f}, {y:.2f}) is not free for the robot"
            )
        self.x, self.y, self.yaw = x, y, wrap(yaw)
        self.steps = 0
        self.epoch = new_epoch()  # audio frames' seq restarts with each world
        self.collisions = 0
        self.path_length = 0.0
        self.trajectory: list[tuple[float, float, float]] = [(x, y, self.yaw)]
        self.actions: list[str] = []
        self.seen_step: int | None = None
        self.seen_path_length: float | None = None
        self.verify_calls = 0
        # For the failure breakdown: the first verifier call with the source in view
        # (however small) and the first that said "yes" to it.
        self.looked_step: int | None = None
        self.yes_step: int | None = None
        self.reported: list[tuple[int, EmergencyClass | None]] = []
        self.source_item = camera.Item.from_source(episode.source, scene)
        self._decoys = [
            camera.Item(o.id, o.category, o.position, o.size, o.height, o.yaw)
            for o in scene.objects
            if o.category in DECOYS
        ]
        # Decoy verdicts already drawn: decoy id -> [(bearing, distance, yes)].
        self._decoy_draws: dict[str, list[tuple[float, float, bool]]] = {}
        self._audio_events = self._schedule_audio()
        self._emergency_end: float | None = None
        self._signals: dict[tuple[str, int], NDArray[np.float32]] = {}
        self._check_seen()

    # --- actions ------------------------------------------------------------------

    @property
    def budget_left(self) -> int:
        return self.episode.step_budget - self.steps

    @property
    def t(self) -> float:
        return self.steps * self.settings.step_dt

    def pose(self) -> Pose:
        return Pose(x=self.x, y=self.y, yaw=self.yaw, t=self.t, step=self.steps)

    def step(self, action: str) -> StepReply:
        if self.budget_left <= 0:
            return StepReply(
                pose=self.pose(),
                collided=False,
                steps_used=self.steps,
                budget=self.episode.step_budget,
                error=ErrorCode.BUDGET_EXHAUSTED,
            )
        collided = False
        s = self.settings
        if action == "turn_left":
            self.yaw = wrap(self.yaw + math.radians(s.turn_deg))
        elif action == "turn_right":
            self.yaw = wrap(self.yaw - math.radians(s.turn_deg))
        elif action == "forward":
            nx = self.x + s.forward_m * math.cos(self.yaw)
            ny = self.y + s.forward_m * math.sin(self.yaw)
            if self.grid.segment_clear((self.x, self.y), (nx, ny), s.robot_radius):
                self.x, self.y = nx, ny
                self.path_length += s.forward_m
            else:
                collided = True
                self.collisions += 1
        elif action != "listen":
            return StepReply(
                pose=self.pose(),
                collided=False,
                steps_used=self.steps,
                budget=self.episode.step_budget,
                error=ErrorCode.BAD_ACTION,
            )
        self.steps += 1
        self.actions.append(action)
        self.trajectory.append((self.x, self.y, self.yaw))
        if action != "listen":
            self._check_seen()
        return StepReply(
            pose=self.pose(),
            collided=collided,
            steps_used=self.steps,
            budget=self.episode.step_budget,
        )

    # --- sound -----------------------------------------------------------------------

    def _schedule_audio(self) -> list[tuple[str, tuple[float, float], float, int]]:
        """(sound, position, start time, variant) of every sound in the episode."""
        ep, a, dt = self.episode, self.episode.audio, self.settings.step_dt
        horizon = ep.step_budget * dt + self.settings.listen_window_s
        # The sound has just happened when the episode starts: the first listen hears all of it.
        t0 = -1.0
        events: list[tuple[str, tuple[float, float], float, int]] = []
        if a.sound in ALARM_SOUNDS:
            period = 4.0 if a.pattern != "aperiodic" else horizon
            # An alarm sounds its pattern back to back until it is silenced.
            burst = 8.0
        else:
            period = a.period_steps * dt
            burst = 0.0
        stop = horizon if a.pattern != "semi_periodic" or a.stop_step is None else a.stop_step * dt
        n = 0
        t = t0
        while t < stop:
            events.append((a.sound, ep.source.position, t, n))
            n += 1
            if a.pattern == "aperiodic":
                if burst:
                    # An aperiodic alarm starts and stops quickly: two cycles.
                    events.append((a.sound, ep.source.position, t + 4.0, n))
                break
            t += period
        if a.pattern == "semi_periodic" and a.extra_positions and a.extra_from_step is not None:
            t = a.extra_from_step * dt
            k = 0
            while t < horizon:
                for p in a.extra_positions:
                    events.append((a.sound, p, t, 1000 + k))
                    k += 1
                t += 4.0 if burst else period
        for i, d in enumerate(ep.distractors):
            t_d = 1.0 + _unit(ep.seed, "distractor", i) * min(horizon, 60.0)
            xy = self._random_free_point(("distractor", i))
            events.append((d, xy, t_d, 2000 + i))
        return events

    def nothing_more_to_hear(self) -> bool:
        """Whether every emergency-class sound of the episode has ended (distractors aside)."""
        if self._emergency_end is None:
            # Lengths are known without rendering (a scheduled alarm repeats many times).
            rate = self.settings.audio_rate
            ends = [
                t0 + self._length(sound) / rate
                for sound, _, t0, variant in self._audio_events
                if variant < 2000
            ]
            self._emergency_end = max(ends) if ends else -math.inf
        return self.t > self._emergency_end + self.settings.listen_window_s

    def _random_free_point(self, key: object) -> tuple[float, float]:
        rows, cols = np.nonzero(self._free)
        k = int(_unit(self.episode.seed, key) * rows.size)
        return self.grid.to_world((int(rows[k]), int(cols[k])))

    def _signal(self, sound: str, variant: int) -> NDArray[np.float32]:
        key = (sound, variant)
        if key not in self._signals:
            rng = np.random.default_rng([self.episode.seed, variant, len(sound)])
            self._signals[key] = render_source(sound, self.settings.audio_rate, rng)
        return self._signals[key]

    def _length(self, sound: str) -> int:
        """Samples in ``render_source(sound)`` at its default duration (inf-safe if unknown)."""
        dur = DEFAULT_DURATION.get(sound)
        return int(round(dur * self.settings.audio_rate)) if dur is not None else 1 << 40

    def listen(self) -> tuple[NDArray[np.float32], AudioFrameHeader]:
        """The window the robot just collected: the last few seconds at its microphones."""
        s = self.settings
        t_end = self.t
        t_start = t_end - s.listen_window_s
        level = 10.0 ** (self.episode.audio.level_db / 20.0)
        sources = []
        sounding: list[tuple[float, float]] = []
        for sound, pos, t0, variant in self._audio_events:
            # Only sounds overlapping the window are rendered: their length is known
            # beforehand, and rendering every scheduled repeat costs ~9 ms each.
            if t0 >= t_end or t0 + self._length(sound) / s.audio_rate <= t_start:
                continue
            sig = self._signal(sound, variant)
            if t0 + len(sig) / s.audio_rate > t_start:
                sources.append((sig * level if variant < 2000 else sig, pos, t0))
                if variant < 2000:
                    sounding.append(pos)
        rng = np.random.default_rng([self.episode.seed, self.steps, 7])
        pcm = acoustics.render_at_robot(
            self.scene,
            self.grid,
            _merge_same_place(sources, s.audio_rate),
            (self.x, self.y, self.yaw),
            (t_start, t_end),
            rng,
            model=acoustics.AcousticModel(rate=s.audio_rate),
        )
        direction = None
        if sounding:
            # The research's pseudo-truth points to the doorway of the nearest (loudest) one.
            # Repeats of one sound share a position: measure each place once.
            unique = list(dict.fromkeys(sounding))
            r = s.robot_radius
            nearest = (
                unique[0]
                if len(unique) == 1
                else min(
                    unique,
                    key=lambda p: acoustics.geodesic_length(self.grid, p, (self.x, self.y), r),
                )
            )
            direction = acoustics.pseudo_truth_direction(
                self.grid, nearest, (self.x, self.y), s.robot_radius
            )
            if s.direction == "noisy":
                noise = np.random.default_rng([self.episode.seed, self.steps, 11])
                direction = wrap(direction + float(noise.vonmises(0.0, s.direction_kappa)))
            elif s.direction == "estimated":
                direction = self._estimated_direction(pcm)
        header = AudioFrameHeader(
            rate=s.audio_rate,
            channels=int(pcm.shape[1]),
            dtype="float32",
            t_start=t_start,
            seq=self.steps,
            epoch=self.epoch,
            source="sim",
            privileged_direction=direction,
            robot_pose=self.pose(),
        )
        return pcm, header

    def _estimated_direction(self, pcm: NDArray[np.float32]) -> float | None:
        """SRP-PHAT on the rendered window, as a robot's array would estimate it."""
        from perception import doa

        mics = acoustics.AcousticModel().mic_positions
        geometry = doa.MicArrayGeometry(positions=mics)
        est = doa.estimate("srp_phat", pcm, self.settings.audio_rate, geometry)
        return None if est is None else wrap(self.yaw + est.angle)

    # --- camera and verification ------------------------------------------------------

    def _items(self) -> list[camera.Item]:
        return [self.source_item]

    def capture(self) -> tuple[bytes, ImageHeader]:
        frame = camera.render(
            self.scene, self.grid, (self.x, self.y, self.yaw), self._items(), self.camera
        )
        jpeg, att = frame.to_image_message(self.t, self.steps, self.pose())
        from interfaces.messages import decode

        return jpeg, decode(ImageHeader, att)

    def _maybe_visible(self, item: camera.Item) -> bool:
        """Cheap rejection before rendering: distance, field of view, walls in between."""
        d = camera.footprint_distance(item, self.x, self.y)
        if d > self.settings.view_max_distance:
            return False
        dx, dy = item.position[0] - self.x, item.position[1] - self.y
        half = 0.5 * math.hypot(*item.size)
        spread = math.atan2(half, max(1e-3, math.hypot(dx, dy)))
        if (
            abs(wrap(math.atan2(dy, dx) - self.yaw))
            > math.radians(self.settings.hfov_deg) / 2 + spread
        ):
            return False
        walls = camera.CameraScene.prepare(self.scene).walls
        # Seen if a line to its centre or to a corner crosses no wall.
        points = [item.position, *_corners(item)]
        return bool(np.any(camera.wall_crossings(walls, (self.x, self.y), points) == 0))

    def view_of(self, item: camera.Item) -> camera.ViewInfo | None:
        if not self._maybe_visible(item):
            return None
        others = [] if item is self.source_item else [self.source_item]
        return camera.item_in_view(
            self.scene,
            self.grid,
            (self.x, self.y, self.yaw),
            item,
            self.camera,
            self.settings.view_min_fraction,
            self.settings.view_max_distance,
            others=others,
        )

    def _surely_hidden(self, item: camera.Item) -> bool:
        """Cheap checks that prove ``view_of(item).visible`` is False (geometry, coarse frame)."""
        return not self._maybe_visible(item) or not self._visible(item, coarse_only=True)

    def _visible(self, item: camera.Item, coarse_only: bool = False) -> bool:
        s = self.settings
        others = [] if item is self.source_item else [self.source_item]
        pose = (self.x, self.y, self.yaw)
        if coarse_only:
            return camera.item_visible(
                self.scene,
                pose,
                item,
                self._coarse_camera,
                0.25 * s.view_min_fraction,
                s.view_max_distance,
                others,
            )
        return camera.item_visible(
            self.scene,
            pose,
            item,
            self.camera,
            s.view_min_fraction,
            s.view_max_distance,
            others,
            coarse=self._coarse_camera,
        )

    def is_visible(self, item: camera.Item) -> bool:
        """``view_of(item).visible`` without measuring the hidden fraction."""
        return self._maybe_visible(item) and self._visible(item)

    def source_visible(self) -> bool:
        return self.is_visible(self.source_item)

    def good_view(self) -> bool:
        """Whether the source fills the good-view share of the frame, near, in line of sight."""
        s = self.settings
        item = self.source_item
        if camera.footprint_distance(item, self.x, self.y) > s.success_max_distance:
            return False
        if not self._maybe_visible(item):
            return False
        return camera.item_visible(
            self.scene,
            (self.x, self.y, self.yaw),
            item,
            self.camera,
            s.success_min_fraction,
            s.success_max_distance,
            coarse=self._coarse_camera,
        )

    def _check_seen(self) -> None:
        # AudioGoal success: a good view reached by the robot's own moves (the start
        # pose does not count: the sound came first, the agent must get there).
        if self.seen_step is None and self.steps > 0 and self.good_view():
            self.seen_step = self.steps
            self.seen_path_length = self.path_length

    def verify(self) -> ViewVerdict:
        """What the simulated VLM says about the current view (errors modelled, seeded)."""
        m = self.settings.verifier
        self.verify_calls += 1
        call = self.verify_calls
        src = self.episode.source
        # The hidden fraction matters only for a real emergency's miss rate.
        maybe = src.is_emergency and not self._surely_hidden(self.source_item)
        view = self.view_of(self.source_item) if maybe else None
        src_visible = (
            view.visible
            if view is not None
            else (not src.is_emergency and self.is_visible(self.source_item))
        )
        if src.is_emergency and view is not None and view.visible:
            if self.looked_step is None:
                self.looked_step = self.steps
            p_miss = m.p_miss(view.fraction, view.distance, view.occluded_fraction)
            if _unit(self.episode.seed, "miss", call) >= p_miss:
                if self.yes_step is None:
                    self.yes_step = self.steps
                cls = EmergencyClass.FALL if src.kind == "person" else EmergencyClass.FIRE
                what = (
                    "A person is lying on the floor"
                    if cls == EmergencyClass.FALL
                    else "There are open flames and smoke"
                )
                return self._report(
                    ViewVerdict(
                        True,
                        cls,
                        1.0 - p_miss,
                        f"Yes. {what} about {view.distance:.1f} m ahead.",
                        True,
                        self.source_item.position,
                    )
                )
            return ViewVerdict(
                False, None, 1.0 - p_miss, "No. Nothing in this view looks like an emergency.", True
            )
        for decoy in self._decoys:
            if not self.is_visible(decoy):
                continue
            if self._decoy_says_yes(decoy):
                cls = DECOYS[decoy.category]
                text = {
                    "clothes_pile": "Yes. Something that may be a person is lying on the floor.",
                    "candle": "Yes. There is an open flame.",
                    "tv": "Yes. Flames are visible.",
                    "fireplace": "Yes. There is a fire in the room.",
                }[decoy.category]
                return self._report(ViewVerdict(True, cls, 0.6, text, src_visible, decoy.position))
        if _unit(self.episode.seed, "false", call) < m.p_false_other:
            return self._report(
                ViewVerdict(
                    True,
                    EmergencyClass.OTHER,
                    0.5,
                    "Yes. Something looks wrong here.",
                    src_visible,
                )
            )
        return ViewVerdict(
            False,
            None,
            0.9,
            "No. The room looks normal; nobody is on the floor and nothing is burning.",
            src_visible,
        )

    def _decoy_says_yes(self, decoy: camera.Item) -> bool:
        """The verdict on a decoy from here: the one already drawn from about this side
        and distance, or a fresh draw from a clearly different side or much closer."""
        m = self.settings.verifier
        dx, dy = self.x - decoy.position[0], self.y - decoy.position[1]
        bearing, dist = math.atan2(dy, dx), math.hypot(dx, dy)
        draws = self._decoy_draws.setdefault(decoy.id, [])
        for b, d, yes in draws:
            if abs(wrap(bearing - b)) <= m.same_side_rad and abs(dist - d) <= m.same_range_m:
                return yes
        p = m.p_decoy if not draws else m.p_decoy_fresh
        yes = _unit(self.episode.seed, "decoy", decoy.id, len(draws)) < p
        draws.append((bearing, dist, yes))
        return yes

    def _report(self, v: ViewVerdict) -> ViewVerdict:
        self.reported.append((self.steps, v.emergency_class))
        return v


def _merge_same_place(
    sources: list[tuple[NDArray[np.float32], tuple[float, float], float]], rate: int
) -> list[tuple[NDArray[np.float32], tuple[float, float], float]]:
    """Repeats of a sound from one place as one signal: rendering is linear and the path
    (delay, filters, reverberant tail) is the same, so one render replaces several."""
    groups: dict[tuple[float, float], list[tuple[NDArray[np.float32], float]]] = {}
    for sig, pos, t0 in sources:
        groups.setdefault(pos, []).append((sig, t0))
    out: list[tuple[NDArray[np.float32], tuple[float, float], float]] = []
    for pos, parts in groups.items():
        t_first = min(t0 for _, t0 in parts)
        offsets = [(t0 - t_first) * rate for _, t0 in parts]
        if len(parts) == 1 or any(abs(o - round(o)) > 1e-6 for o in offsets):
            out.extend((sig, pos, t0) for sig, t0 in parts)
            continue
        length = max(round(o) + sig.size for o, (sig, _) in zip(offsets, parts, strict=True))
        merged = np.zeros(length, dtype=np.float32)
        for o, (sig, _) in zip(offsets, parts, strict=True):
            merged[round(o) : round(o) + sig.size] += sig
        out.append((merged, pos, t_first))
    return out


def _corners(item: camera.Item) -> list[tuple[float, float]]:
    w, d = item.size[0] / 2, item.size[1] / 2
    c, s = math.cos(item.yaw), math.sin(item.yaw)
    x, y = item.position
    return [(x + c * a - s * b, y + s * a + c * b) for a, b in ((-w, -d), (w, -d), (w, d), (-w, d))]
