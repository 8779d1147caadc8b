"""Direction of arrival on synthetic plane waves with known (fractional) delays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from interfaces.angles import wrap
from perception.doa import (
    MicArrayGeometry,
    angular_error,
    estimate,
    gcc_phat_doa,
    loudest_mic,
)

RATE = 16000


def plane_wave(
    angle: float,
    geometry: MicArrayGeometry,
    n: int = RATE,
    snr_db: float | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Broadband noise from far-field direction ``angle``, delayed per mic in the
    frequency domain (exact fractional delays: a 4.5 cm array spans ~2 samples)."""
    rng = np.random.default_rng(seed)
    s = rng.standard_normal(n)
    spec = np.fft.rfft(s)
    f = np.fft.rfftfreq(n, 1.0 / RATE)
    u = np.array([math.cos(angle), math.sin(angle)])
    delays = -(geometry.array() @ u) / geometry.speed_of_sound
    x = np.stack([np.fft.irfft(spec * np.exp(-2j * np.pi * f * d), n) for d in delays], axis=1)
    if snr_db is not None:
        x += rng.standard_normal(x.shape) * x.std() * 10 ** (-snr_db / 20)
    return x.astype(np.float32)


SQUARE = MicArrayGeometry.circular(4, 0.045, first_angle=math.pi / 4)
HEX = MicArrayGeometry.circular(6, 0.0463)


@pytest.mark.parametrize("geometry", [SQUARE, HEX], ids=["4-mic", "6-mic"])
@pytest.mark.parametrize("deg", [0.0, 37.0, 90.0, 151.5, -179.0, -63.0])
def test_srp_phat_recovers_the_angle_of_a_plane_wave(
    geometry: MicArrayGeometry, deg: float
) -> None:
    est = gcc_phat_doa(plane_wave(math.radians(deg), geometry, snr_db=10.0), RATE, geometry)
    assert est is not None and est.method == "srp_phat"
    assert math.degrees(angular_error(est.angle, math.radians(deg))) < 3.0
    assert -math.pi < est.angle <= math.pi
    assert math.radians(2.0) <= est.sigma < math.radians(45.0)


def test_two_mic_front_back_ambiguity_shows_in_sigma() -> None:
    # Two mics on the y axis cannot tell 30° from 150°: sigma must say so.
    pair = MicArrayGeometry(positions=((0.0, 0.05), (0.0, -0.05)))
    est = gcc_phat_doa(plane_wave(math.radians(30.0), pair), RATE, pair)
    assert est is not None
    err = min(
        angular_error(est.angle, math.radians(30.0)), angular_error(est.angle, math.radians(150.0))
    )
    assert math.degrees(err) < 5.0
    assert est.sigma > math.radians(40.0)
    square = gcc_phat_doa(plane_wave(math.radians(30.0), SQUARE), RATE, SQUARE)
    assert square is not None and square.sigma < est.sigma


def test_silent_or_broken_windows_give_no_direction() -> None:
    assert gcc_phat_doa(np.zeros((RATE, 4), np.float32), RATE, SQUARE) is None
    assert loudest_mic(np.zeros((RATE, 4), np.float32), SQUARE) is None
    bad = plane_wave(0.3, SQUARE)
    bad[10, 2] = np.nan
    assert gcc_phat_doa(bad, RATE, SQUARE) is None
    with pytest.raises(ValueError, match=r"\(frames, 4\)"):
        gcc_phat_doa(np.zeros((RATE, 3)), RATE, SQUARE)


@pytest.mark.parametrize("loud", [0, 1, 2, 3])
def test_loudest_mic_picks_the_side_the_sound_is_on(loud: int) -> None:
    # Mics face 45°, 135°, -135°, -45°; the one facing the source is loudest.
    rng = np.random.default_rng(loud)
    x = rng.standard_normal((RATE, 4)).astype(np.float32) * 0.1
    x[:, loud] *= 3.0
    est = loudest_mic(x, SQUARE)
    assert est is not None and est.method == "loudest_mic"
    assert est.angle == pytest.approx(wrap(math.pi / 4 + loud * math.pi / 2))
    # A uniform error over a 90° sector: sigma = 90° / sqrt(12) ≈ 26°.
    assert math.degrees(est.sigma) == pytest.approx(90.0 / math.sqrt(12.0))


def test_loudest_mic_uses_configured_facings() -> None:
    geometry = MicArrayGeometry(positions=((0.1, 0.0), (-0.1, 0.0)), facing=(0.0, math.pi))
    x = np.ones((100, 2), np.float32)
    x[::2] = -1.0
    x[:, 1] *= 0.2
    est = loudest_mic(x, geometry)
    assert est is not None and est.angle == pytest.approx(0.0)


def test_geometry_and_method_are_validated() -> None:
    with pytest.raises(ValueError, match="facing"):
        MicArrayGeometry(positions=((0.0, 0.0), (0.1, 0.0)), facing=(0.0,))
    with pytest.raises(ValueError, match="positions"):
        MicArrayGeometry(positions=())
    with pytest.raises(ValueError, match="method"):
        estimate("music", np.zeros((10, 4)), RATE, SQUARE)
    est = estimate("srp_phat", plane_wave(1.0, SQUARE), RATE, SQUARE)
    assert est is not None and angular_error(est.angle, 1.0) < math.radians(3.0)
