"""Sound direction of arrival (DOA) from the robot's microphone array.

Angles are in the robot frame: radians, 0 = robot forward (+x), counter-clockwise
positive (+y is the robot's left), wrapped to (-pi, pi].

Two estimators:

* :func:`loudest_mic`: the research's real-robot method, the orientation of the
  microphone with the highest level. Its resolution is the array's angular spacing,
  so sigma is the standard deviation of a uniform error over that sector.
* :func:`gcc_phat_doa`: far-field steered response power with the PHAT weighting
  (SRP-PHAT, i.e. the sum of pairwise GCC-PHAT correlations evaluated at each
  candidate angle's time differences), on a grid with parabolic refinement. It is
  computed in the frequency domain, so fractional delays need no interpolation.
  Sigma comes from the main lobe's width, rival peaks (front/back ambiguity,
  reflections) and how far the peak stands out (diffuse, reverberant sound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from interfaces.angles import wrap


@dataclass(frozen=True)
class DoaEstimate:
    angle: float  # robot frame, rad, 0 = forward, CCW positive
    sigma: float  # rad
    method: str


@dataclass(frozen=True)
class MicArrayGeometry:
    """Microphone positions (x forward, y left; metres) in the robot frame, one per channel."""

    positions: tuple[tuple[float, float], ...]
    # Direction each capsule faces (rad, robot frame); empty: outward from the centre.
    facing: tuple[float, ...] = ()
    speed_of_sound: float = 343.0

    def __post_init__(self) -> None:
        if len(self.positions) < 1:
            raise ValueError("positions: expected at least one microphone")
        for i, p in enumerate(self.positions):
            if len(p) != 2 or not all(math.isfinite(v) for v in p):
                raise ValueError(f"positions[{i}]: expected (x, y) in metres, got {p!r}")
        if self.facing and len(self.facing) != len(self.positions):
            raise ValueError(
                f"facing: expected {len(self.positions)} angles (one per mic), "
                f"got {len(self.facing)}"
            )
        if not 200.0 <= self.speed_of_sound <= 400.0:
            raise ValueError(f"speed_of_sound: expected 200–400 m/s, got {self.speed_of_sound}")

    @classmethod
    def circular(cls, n: int, radius: float, first_angle: float = 0.0) -> MicArrayGeometry:
        """``n`` mics evenly on a circle, the first at ``first_angle`` (rad)."""
        angles = [first_angle + 2.0 * math.pi * i / n for i in range(n)]
        return cls(
            positions=tuple((radius * math.cos(a), radius * math.sin(a)) for a in angles),
        )

    @property
    def n_mics(self) -> int:
        return len(self.positions)

    def array(self) -> NDArray[np.float64]:
        return np.asarray(self.positions, dtype=np.float64)

    def facings(self) -> NDArray[np.float64]:
        if self.facing:
            return np.asarray(self.facing, dtype=np.float64)
        p = self.array()
        centred = p - p.mean(axis=0)
        return np.asarray(np.arctan2(centred[:, 1], centred[:, 0]), dtype=np.float64)


def angular_error(a: float, b: float) -> float:
    return abs(wrap(a - b))


def _check_window(window: NDArray[Any], geometry: MicArrayGeometry) -> NDArray[np.float64]:
    x = np.asarray(window, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != geometry.n_mics:
        raise ValueError(
            f"window: expected shape (frames, {geometry.n_mics}) for this array, got {x.shape}"
        )
    return x


def loudest_mic(window: NDArray[Any], geometry: MicArrayGeometry) -> DoaEstimate | None:
    """Orientation of the loudest microphone; None when the window is silent or not finite."""
    x = _check_window(window, geometry)
    if not np.isfinite(x).all():
        return None
    x = x - x.mean(axis=0)
    rms = np.sqrt(np.mean(x * x, axis=0))
    if float(rms.max()) <= 1e-9:
        return None
    i = int(np.argmax(rms))
    facings = geometry.facings()
    if geometry.n_mics == 1:
        return DoaEstimate(float(wrap(facings[0])), math.pi / math.sqrt(3.0), "loudest_mic")
    # The chosen mic "owns" the sector halfway to each angular neighbour.
    order = np.sort(np.mod(facings, 2.0 * math.pi))
    gaps = np.diff(np.concatenate([order, order[:1] + 2.0 * math.pi]))
    k = int(np.argmin(np.abs(np.angle(np.exp(1j * (order - facings[i]))))))
    width = 0.5 * (gaps[k] + gaps[k - 1])
    return DoaEstimate(float(wrap(facings[i])), float(width / math.sqrt(12.0)), "loudest_mic")


@dataclass(frozen=True)
class SrpSettings:
    nfft: int = 1024
    f_min: float = 200.0
    f_max: float = 7000.0
    grid_deg: float = 1.0
    # A rival peak at least this fraction of the main peak's height makes the
    # estimate ambiguous: sigma widens to cover both.
    rival_ratio: float = 0.6
    # sigma is divided by prominence ** exponent, where prominence = (peak - median)
    # / (peak + |median|) is near 1 for one clean plane wave and falls in reverberant
    # or diffuse sound (0.5 made 2 sigma cover 98 % of errors in a reverberant room
    # and 84 % through a doorway in sim_backend.bench.eval_doa's scenes; 0 disables it).
    prominence_exponent: float = 0.5
    min_sigma_deg: float = 2.0

    def __post_init__(self) -> None:
        if self.nfft < 64 or self.nfft & (self.nfft - 1):
            raise ValueError(f"nfft: expected a power of two >= 64, got {self.nfft}")
        if not 0.0 <= self.f_min < self.f_max:
            raise ValueError(
                f"f_min/f_max: expected 0 <= f_min < f_max, got {self.f_min}, {self.f_max}"
            )
        if not 0.1 <= self.grid_deg <= 10.0:
            raise ValueError(f"grid_deg: expected 0.1–10, got {self.grid_deg}")
        if not 0.0 < self.rival_ratio <= 1.0:
            raise ValueError(f"rival_ratio: expected in (0, 1], got {self.rival_ratio}")
        if not 0.0 <= self.prominence_exponent <= 3.0:
            raise ValueError(f"prominence_exponent: expected 0–3, got {self.prominence_exponent}")


@lru_cache(maxsize=16)
def _steering(
    geometry: MicArrayGeometry, rate: int, nfft: int, f_min: float, f_max: float, grid_deg: float
) -> tuple[
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.complex128],
    NDArray[np.float64],
]:
    p = geometry.array()
    ii, jj = np.triu_indices(geometry.n_mics, k=1)
    freqs = np.fft.rfftfreq(nfft, 1.0 / rate)
    band = np.flatnonzero((freqs >= f_min) & (freqs <= min(f_max, rate / 2.0)))
    grid = np.deg2rad(np.arange(-180.0, 180.0, grid_deg))
    u = np.stack([np.cos(grid), np.sin(grid)], axis=1)  # (angles, 2)
    # A plane wave from direction u reaches mic k at -p_k·u / c (earlier when
    # the mic is nearer the source); pair delay tau_ij = t_i - t_j.
    tau = -((p[ii] - p[jj]) @ u.T).T / geometry.speed_of_sound  # (angles, pairs)
    # GCC of pair (i, j) at lag tau is sum_f G_ij(f) exp(+j 2 pi f tau) when
    # G_ij = X_i conj(X_j) and x_i(t) = s(t - t_i).
    steer = np.exp(2j * np.pi * tau[:, :, None] * freqs[band][None, None, :])
    return ii, jj, band, steer.reshape(len(grid), -1), grid


def srp_phat_map(
    window: NDArray[Any], rate: int, geometry: MicArrayGeometry, settings: SrpSettings | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """(grid angles, SRP-PHAT power) for a window; None when silent or too short."""
    s = settings or SrpSettings()
    x = _check_window(window, geometry)
    if geometry.n_mics < 2 or not np.isfinite(x).all() or x.shape[0] < s.nfft:
        return None
    x = x - x.mean(axis=0)
    if float(np.abs(x).max()) <= 1e-9:
        return None
    hop = s.nfft // 2
    n_frames = 1 + (x.shape[0] - s.nfft) // hop
    idx = np.arange(s.nfft)[None, :] + hop * np.arange(n_frames)[:, None]
    frames = x[idx] * np.hanning(s.nfft)[None, :, None]  # (frames, nfft, mics)
    spec = np.fft.rfft(frames, axis=1)
    ii, jj, band, steer, grid = _steering(geometry, rate, s.nfft, s.f_min, s.f_max, s.grid_deg)
    cross = spec[:, band][:, :, ii] * np.conj(spec[:, band][:, :, jj])  # (frames, f, pairs)
    cross /= np.maximum(np.abs(cross), 1e-12)  # PHAT: keep only the phase
    g = cross.mean(axis=0).T.reshape(-1)  # (pairs * f,), matching steer's layout
    power = np.real(steer @ g) / max(1, len(band) * len(ii))
    return grid, power


def gcc_phat_doa(
    window: NDArray[Any], rate: int, geometry: MicArrayGeometry, settings: SrpSettings | None = None
) -> DoaEstimate | None:
    """Far-field direction from pairwise GCC-PHAT (SRP-PHAT); None when silent or too short."""
    s = settings or SrpSettings()
    result = srp_phat_map(window, rate, geometry, s)
    if result is None:
        return None
    grid, power = result
    n = len(grid)
    k = int(np.argmax(power))
    # Parabolic refinement of the peak on the circular grid.
    y0, y1, y2 = power[(k - 1) % n], power[k], power[(k + 1) % n]
    denom = y0 - 2.0 * y1 + y2
    offset = 0.5 * (y0 - y2) / denom if denom < 0 else 0.0
    step = math.radians(s.grid_deg)
    angle = wrap(float(grid[k]) + float(np.clip(offset, -0.5, 0.5)) * step)

    base = float(np.median(power))
    height = float(y1) - base
    min_sigma = math.radians(s.min_sigma_deg)
    if height <= 1e-12:
        return DoaEstimate(angle, math.pi / math.sqrt(3.0), "srp_phat")
    # Main lobe: walk out from the peak to half height above the median.
    half = base + 0.5 * height
    left = right = 0
    while left < n // 2 and power[(k - left - 1) % n] > half:
        left += 1
    while right < n // 2 and power[(k + right + 1) % n] > half:
        right += 1
    hwhm = 0.5 * (left + right + 1) * step
    sigma = hwhm / 1.1774  # Gaussian: HWHM = sigma * sqrt(2 ln 2)
    # Rival peaks outside the main lobe (local maxima) widen sigma to span them.
    is_max = (power > np.roll(power, 1)) & (power >= np.roll(power, -1))
    lobe = {(k + d) % n for d in range(-left - 1, right + 2)}
    for r in np.flatnonzero(is_max):
        if int(r) in lobe:
            continue
        if power[r] - base >= s.rival_ratio * height:
            sigma = max(sigma, angular_error(float(grid[r]), angle) / 2.0)
    prominence = height / (float(y1) + abs(base) + 1e-12)
    sigma /= max(prominence, 0.05) ** s.prominence_exponent
    return DoaEstimate(angle, float(min(max(sigma, min_sigma), math.pi)), "srp_phat")


def estimate(
    method: str, window: NDArray[Any], rate: int, geometry: MicArrayGeometry
) -> DoaEstimate | None:
    """Dispatch by configured method name: ``"loudest_mic"`` or ``"srp_phat"``."""
    if method == "loudest_mic":
        return loudest_mic(window, geometry)
    if method in ("srp_phat", "gcc_phat"):
        return gcc_phat_doa(window, rate, geometry)
    raise ValueError(f"method: expected 'loudest_mic' or 'srp_phat', got {method!r}")
