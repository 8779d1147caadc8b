"""Sound propagation to the robot's microphones and the pseudo-truth direction."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from sim_backend.acoustics import (
    AcousticModel,
    Emission,
    geodesic_length,
    propagate,
    pseudo_truth_direction,
    render_at_robot,
    schedule_distractors,
)
from sim_backend.raster import rasterize
from sim_backend.scene import Scene, load_scene, parse_scene
from world_model.maps import GridMap

RATE = 16000
HOME = Path(__file__).parents[2] / "sim_backend/homes/example_home.json"
NOISE_RMS = 10 ** (-55 / 20)


def thud(seed: int = 0, peak: float = 0.5) -> NDArray[np.float32]:
    """A fall-like impact: a decaying low rumble with a noisy attack (not sound_sources)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(0.5 * RATE)) / RATE
    x = np.sin(2 * np.pi * 70 * t) * np.exp(-t / 0.08) + 0.3 * rng.standard_normal(t.size) * np.exp(
        -t / 0.02
    )
    out: NDArray[np.float32] = (x / np.abs(x).max() * peak).astype(np.float32)
    return out


def noise_burst(seed: int = 0, seconds: float = 1.0) -> NDArray[np.float32]:
    return (0.3 * np.random.default_rng(seed).standard_normal(int(seconds * RATE))).astype(
        np.float32
    )


@pytest.fixture(scope="module")
def home() -> Scene:
    return load_scene(HOME)


@pytest.fixture(scope="module")
def home_grid(home: Scene) -> GridMap:
    return rasterize(home, 0.05)


@pytest.fixture(scope="module")
def hall() -> Scene:
    return parse_scene(
        {
            "format": "homeemergency-scene",
            "version": 1,
            "name": "hall",
            "rooms": [
                {"id": "h", "type": "other", "polygons": [[[0, 0], [20, 0], [20, 6], [0, 6]]]}
            ],
        }
    )


def peak_snr_db(pcm: NDArray[np.float32]) -> float:
    return 20 * math.log10(float(np.abs(pcm).max()) / NOISE_RMS)


def quiet_render(
    model: AcousticModel,
    scene: Scene,
    src: Emission,
    pose: tuple[float, float, float],
    window: tuple[float, float] = (0.0, 2.0),
) -> NDArray[np.float32]:
    return model.render_at_robot(
        scene, None, [src], pose, window, np.random.default_rng(0), include_noise=False
    )


def test_output_shape_dtype_and_finite(home: Scene, home_grid: GridMap) -> None:
    model = AcousticModel()
    pcm = model.render_at_robot(
        home,
        home_grid,
        [(thud(), (2.0, 8.0), 0.5)],
        (5.25, 7.0, 0.0),
        (0.0, 4.0),
        np.random.default_rng(1),
    )
    assert pcm.shape == (4 * RATE, 4) and pcm.dtype == np.float32
    assert np.all(np.isfinite(pcm)) and np.abs(pcm).max() <= 1.0
    # Before the sound arrives there is only the background noise, near its configured level.
    before = pcm[: int(0.4 * RATE)]
    rms_db = 20 * math.log10(float(np.sqrt(np.mean(before**2))))
    assert rms_db == pytest.approx(-55.0, abs=1.0)


def test_same_rng_same_output_and_different_rng_differs(home: Scene) -> None:
    model = AcousticModel()
    args = ([(thud(), (2.0, 8.0), 0.2)], (7.5, 2.0, 1.0), (0.0, 2.0))
    a = model.render_at_robot(home, None, *args, np.random.default_rng(5))
    b = model.render_at_robot(home, None, *args, np.random.default_rng(5))
    c = model.render_at_robot(home, None, *args, np.random.default_rng(6))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_snr_falls_with_distance(hall: Scene) -> None:
    model = AcousticModel()
    snrs = [
        peak_snr_db(
            quiet_render(model, hall, Emission(thud(), (1.0, 3.0), 0.1), (1.0 + d, 3.0, 0.0))
        )
        for d in (1.0, 2.0, 4.0, 8.0, 16.0)
    ]
    assert all(a > b for a, b in zip(snrs, snrs[1:], strict=False)), snrs
    assert snrs[0] - snrs[-1] > 12.0


def test_walls_cost_level_and_the_door_path_wins(home: Scene) -> None:
    model = AcousticModel()
    # Kitchen source, robot in the hallway just across the wall, away from the kitchen door.
    src, robot = (4.0, 5.8), (5.25, 5.8)
    prop = propagate(model, home, src, robot)
    assert prop.walls == 1 and prop.via == "doors"
    assert prop.direct_gain < prop.door_gain
    # Heard across the wall it is quieter than the same distance in one room.
    open_prop = propagate(model, home, (4.0, 5.8), (2.75, 5.8))
    assert open_prop.walls == 0 and prop.gain < open_prop.gain
    # With soundproof doors the robot hears it through the wall, from the wall's direction.
    sealed = propagate(AcousticModel(door_loss_db=100.0), home, src, robot)
    assert sealed.via == "direct" and sealed.bearing == pytest.approx(math.pi)


def test_two_rooms_away_a_fall_is_well_above_the_noise(home: Scene) -> None:
    model = AcousticModel()
    # Kitchen to the office: through the kitchen door, the hallway and the office door.
    pcm = quiet_render(model, home, Emission(thud(peak=0.5), (2.0, 8.0), 0.1), (7.5, 2.0, 0.0))
    assert propagate(model, home, (2.0, 8.0), (7.5, 2.0)).doors == 2
    assert peak_snr_db(pcm) >= 20.0
    near = quiet_render(model, home, Emission(thud(peak=0.5), (2.0, 8.0), 0.1), (3.0, 8.0, 0.0))
    assert peak_snr_db(near) > peak_snr_db(pcm) + 10.0


def _ray_hits_segment(
    origin: tuple[float, float], bearing: float, a: tuple[float, float], b: tuple[float, float]
) -> bool:
    dx, dy = math.cos(bearing), math.sin(bearing)
    ex, ey = b[0] - a[0], b[1] - a[1]
    denom = dx * ey - dy * ex
    px, py = a[0] - origin[0], a[1] - origin[1]
    t = (px * ey - py * ex) / denom
    u = (px * dy - py * dx) / denom
    return t > 0 and -0.02 <= u <= 1.02


def test_pseudo_truth_points_to_the_kitchen_door(home_grid: GridMap) -> None:
    robot = (5.25, 7.0)
    bearing = pseudo_truth_direction(home_grid, (2.0, 8.0), robot, 0.2)
    assert _ray_hits_segment(robot, bearing, (4.5, 7.0), (4.5, 7.9))
    assert abs(math.remainder(bearing - math.pi, 2 * math.pi)) < math.radians(35)


def test_pseudo_truth_points_to_the_office_door_not_the_source(home_grid: GridMap) -> None:
    robot = (7.5, 2.0)
    bearing = pseudo_truth_direction(home_grid, (2.0, 8.0), robot, 0.2)
    assert _ray_hits_segment(robot, bearing, (7.0, 4.5), (7.9, 4.5))
    direct = math.atan2(8.0 - 2.0, 2.0 - 7.5)
    assert abs(math.remainder(bearing - direct, 2 * math.pi)) > math.radians(30)


def test_pseudo_truth_in_the_same_room_is_the_direct_bearing(home_grid: GridMap) -> None:
    bearing = pseudo_truth_direction(home_grid, (1.0, 6.0), (3.5, 8.5), 0.2)
    assert bearing == pytest.approx(math.atan2(6.0 - 8.5, 1.0 - 3.5))


def test_array_hears_the_arrival_direction(hall: Scene) -> None:
    model = AcousticModel(max_reverb_ratio_db=0.0)
    src = Emission(noise_burst(), (8.0, 3.0), 0.0)
    # Facing the source: mic 0 (front) leads mic 2 (back) and is louder.
    facing = quiet_render(model, hall, src, (4.0, 3.0, 0.0), (0.1, 0.9))
    away = quiet_render(model, hall, src, (4.0, 3.0, math.pi), (0.1, 0.9))

    def delay_of_back_mic(pcm: NDArray[np.float32]) -> int:
        """Samples by which mic 2 (back) lags mic 0 (front)."""
        front, back = pcm[:, 0], pcm[:, 2]
        scores = [
            float(np.dot(front[1000:-1000], back[1000 + k : back.size - 1000 + k]))
            for k in range(-8, 9)
        ]
        return int(np.argmax(scores)) - 8

    # Mics 10 cm apart: about 4.7 samples at 16 kHz.
    assert delay_of_back_mic(facing) in (4, 5)
    assert delay_of_back_mic(away) in (-5, -4)
    rms = np.sqrt(np.mean(facing**2, axis=0))
    # The body shadows the mic facing away; the side mics sit in between.
    assert rms[0] > max(rms[1], rms[3]) and min(rms[1], rms[3]) > rms[2]


def test_arrival_through_a_door_comes_from_the_door(home: Scene) -> None:
    model = AcousticModel()
    prop = propagate(model, home, (2.0, 8.5), (5.25, 6.0))
    assert prop.via == "doors"
    assert _ray_hits_segment((5.25, 6.0), prop.bearing, (4.5, 7.0), (4.5, 7.9))


def test_window_selects_the_right_time(hall: Scene) -> None:
    model = AcousticModel()
    src = Emission(thud(), (1.0, 3.0), 3.0)
    early = quiet_render(model, hall, src, (4.0, 3.0, 0.0), (0.0, 2.0))
    late = quiet_render(model, hall, src, (4.0, 3.0, 0.0), (2.5, 4.5))
    assert np.abs(early).max() == 0.0
    onset = int(np.argmax(np.abs(late[:, 0]) > 0.01)) / RATE + 2.5
    assert onset == pytest.approx(3.0 + 3.0 / 343.0, abs=0.01)


def test_distractors_are_seeded_and_in_the_episode(home: Scene) -> None:
    def fake(kind: str, rate: int, rng: np.random.Generator) -> NDArray[np.float32]:
        return noise_burst(int(rng.integers(1000)), 0.2)

    a = schedule_distractors(home, 120.0, np.random.default_rng(3), per_minute=3.0, signal_fn=fake)
    b = schedule_distractors(home, 120.0, np.random.default_rng(3), per_minute=3.0, signal_fn=fake)
    assert [(e.label, e.position, e.t0) for e in a] == [(e.label, e.position, e.t0) for e in b]
    assert len(a) > 0 and all(0.0 <= e.t0 < 120.0 for e in a)
    assert all(home.room_at(*e.position) is not None for e in a)
    first = a[0]
    window = (first.t0, first.t0 + 1.0)
    quiet = render_at_robot(home, None, [], (5.25, 7.0, 0.0), window, np.random.default_rng(0))
    busy = render_at_robot(home, None, a, (5.25, 7.0, 0.0), window, np.random.default_rng(0))
    assert np.abs(busy).max() > 2 * np.abs(quiet).max()


def test_bad_input_is_rejected_with_the_field_named(hall: Scene) -> None:
    with pytest.raises(ValueError, match="noise_dbfs"):
        AcousticModel(noise_dbfs=10.0)
    with pytest.raises(ValueError, match="mic_positions"):
        AcousticModel(mic_positions=())
    bad = np.full(100, np.nan, dtype=np.float32)
    with pytest.raises(ValueError, match="NaN"):
        render_at_robot(
            hall,
            None,
            [(bad, (1.0, 1.0), 0.0)],
            (2.0, 2.0, 0.0),
            (0.0, 1.0),
            np.random.default_rng(0),
        )
    with pytest.raises(ValueError, match="window"):
        render_at_robot(hall, None, [], (2.0, 2.0, 0.0), (1.0, 1.0), np.random.default_rng(0))


def test_geodesic_length_goes_round_through_the_doors(home_grid: GridMap) -> None:
    straight = math.dist((7.5, 2.0), (2.0, 8.0))
    around = geodesic_length(home_grid, (2.0, 8.0), (7.5, 2.0), 0.2)
    # Office door, hallway, kitchen door: longer than the straight line, not absurdly so.
    assert straight + 0.5 < around < 1.5 * straight
    same_room = geodesic_length(home_grid, (3.0, 1.0), (3.5, 3.5), 0.2)
    assert same_room == pytest.approx(math.dist((3.0, 1.0), (3.5, 3.5)), rel=0.1)
