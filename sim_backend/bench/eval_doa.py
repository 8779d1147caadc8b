"""Measure the direction estimators on multichannel recordings simulated with pyroomacoustics.

    python -m sim_backend.bench.eval_doa [--trials 20] [--seed 0] [--radius 0.045]

Three scenes: free field (anechoic), one reverberant room (RT60 about 0.5 s), and a
source in the next room heard through a doorway (two rooms joined by a 0.9 m
opening, a polygon floor plan extruded to 2.7 m). pyroomacoustics models no
diffraction, so through the doorway only reflections and the line of sight through
the opening reach the array; errors are given against the true bearing of the
source and against the doorway (the research's pseudo-truth in simulation).

The array is 4 capsules on a circle, simulated twice at the same positions: omni
capsules (as a ReSpeaker-style board) and outward-facing cardioids (standing in for
the level differences a robot's body gives, which the loudest-mic method needs).
Prints a Markdown table: median and 90th-percentile angular error (degrees) and
milliseconds per call on a 4 s window.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from perception.doa import DoaEstimate, MicArrayGeometry, angular_error, gcc_phat_doa, loudest_mic

RATE = 16000
WINDOW_S = 4.0
MIC_HEIGHT = 0.9
DOOR = (5.05, 1.95)  # centre of the opening in the doorway scene


def _signal(kind: str, rng: np.random.Generator) -> NDArray[np.float64]:
    n = int(RATE * WINDOW_S)
    t = np.arange(n) / RATE
    if kind == "noise":  # a broadband burst: a voice, a crash
        x = rng.standard_normal(n) * (t < 1.5)
    elif kind == "alarm":  # T3 smoke alarm: three 0.5 s beeps near 3.1 kHz
        phase = np.mod(t, 4.0)  # on 0.5 s, off 0.5 s, three times, then 1.5 s off
        on = (phase < 2.5) & (np.mod(phase, 1.0) < 0.5)
        x = np.sin(2 * np.pi * 3100.0 * t) * on
    elif kind == "thud":  # a fall: a low decaying thump with a short click
        env = np.exp(-t / 0.08)
        x = env * np.sin(2 * np.pi * 90.0 * t) + 0.3 * rng.standard_normal(n) * np.exp(-t / 0.01)
    else:
        raise ValueError(f"unknown signal {kind!r}")
    return x / max(1e-9, float(np.abs(x).max()))


@dataclass
class Scene:
    name: str
    build: Callable[[], Any]
    sample_positions: Callable[
        [np.random.Generator], tuple[NDArray[np.float64], NDArray[np.float64]]
    ]


def _free_field() -> Any:
    import pyroomacoustics as pra

    return pra.ShoeBox([30.0, 30.0, 10.0], fs=RATE, max_order=0)


def _reverberant() -> Any:
    import pyroomacoustics as pra

    dims = [6.0, 5.0, 2.7]
    absorption, max_order = pra.inverse_sabine(0.5, dims)
    return pra.ShoeBox(
        dims, fs=RATE, materials=pra.Material(absorption), max_order=min(max_order, 12)
    )


def _doorway() -> Any:
    import pyroomacoustics as pra

    # Room A [0,5]x[0,4], a 0.1 m wall, room B [5.1,10]x[0,4]; opening y in [1.5, 2.4].
    corners = np.array(
        [
            (0, 0),
            (5, 0),
            (5, 1.5),
            (5.1, 1.5),
            (5.1, 0),
            (10, 0),
            (10, 4),
            (5.1, 4),
            (5.1, 2.4),
            (5, 2.4),
            (5, 4),
            (0, 4),
        ],
        dtype=float,
    ).T
    mat = pra.Material(0.25)
    room = pra.Room.from_corners(corners, fs=RATE, max_order=3, materials=mat)
    room.extrude(2.7, materials=mat)
    return room


def _free_positions(rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    mic = np.array([15.0, 15.0, MIC_HEIGHT])
    a, r = rng.uniform(-math.pi, math.pi), rng.uniform(1.5, 4.0)
    return mic, np.array([15 + r * math.cos(a), 15 + r * math.sin(a), rng.uniform(0.3, 1.6)])


def _room_positions(rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    while True:
        mic = np.array([rng.uniform(1.0, 5.0), rng.uniform(1.0, 4.0), MIC_HEIGHT])
        src = np.array([rng.uniform(0.5, 5.5), rng.uniform(0.5, 4.5), rng.uniform(0.3, 1.6)])
        if np.linalg.norm(src[:2] - mic[:2]) > 1.2:
            return mic, src


def _door_positions(rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    mic = np.array([rng.uniform(1.0, 4.0), rng.uniform(0.8, 3.2), MIC_HEIGHT])
    src = np.array([rng.uniform(6.0, 9.5), rng.uniform(0.5, 3.5), rng.uniform(0.3, 1.6)])
    return mic, src


SCENES = (
    Scene("free field", _free_field, _free_positions),
    Scene("reverberant room", _reverberant, _room_positions),
    Scene("through a doorway", _doorway, _door_positions),
)
SIGNALS = ("noise", "alarm", "thud")


def _record(
    scene: Scene,
    geometry: MicArrayGeometry,
    yaw: float,
    mic: NDArray[np.float64],
    src: NDArray[np.float64],
    signal: NDArray[np.float64],
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(omni, cardioid) recordings, each (frames, mics), from one simulation."""
    import pyroomacoustics as pra
    from pyroomacoustics.directivities import Cardioid, DirectionVector, Omnidirectional

    room = scene.build()
    room.add_source(src.tolist(), signal=signal)
    c, s = math.cos(yaw), math.sin(yaw)
    local = geometry.array()
    world = np.array([[mic[0] + c * x - s * y, mic[1] + s * x + c * y, mic[2]] for x, y in local])
    n = geometry.n_mics
    facings = geometry.facings() + yaw
    directivity: list[Any] = [Omnidirectional() for _ in range(n)]
    directivity += [Cardioid(DirectionVector(math.degrees(f), 90.0, degrees=True)) for f in facings]
    room.add_microphone_array(
        pra.MicrophoneArray(np.concatenate([world, world]).T, RATE, directivity=directivity)
    )
    room.simulate()
    out = np.asarray(room.mic_array.signals, dtype=np.float64).T[: int(RATE * WINDOW_S)]
    if out.shape[0] < int(RATE * WINDOW_S):
        out = np.pad(out, ((0, int(RATE * WINDOW_S) - out.shape[0]), (0, 0)))
    # Sensor noise 30 dB below the loudest channel's level.
    level = float(np.sqrt(np.mean(out**2, axis=0)).max())
    out += rng.standard_normal(out.shape) * level * 10 ** (-30 / 20)
    return out[:, :n], out[:, n:]


def _bearing(frm: NDArray[np.float64], to: tuple[float, float] | NDArray[np.float64]) -> float:
    return math.atan2(float(to[1] - frm[1]), float(to[0] - frm[0]))


def run(trials: int, seed: int, radius: float) -> list[dict[str, Any]]:
    geometry = MicArrayGeometry.circular(4, radius, first_angle=math.pi / 4)
    estimators: list[tuple[str, str, Callable[[NDArray[np.float64]], DoaEstimate | None]]] = [
        ("loudest_mic", "cardioid", lambda w: loudest_mic(w, geometry)),
        ("loudest_mic", "omni", lambda w: loudest_mic(w, geometry)),
        ("srp_phat", "omni", lambda w: gcc_phat_doa(w, RATE, geometry)),
        ("srp_phat", "cardioid", lambda w: gcc_phat_doa(w, RATE, geometry)),
    ]
    rows: list[dict[str, Any]] = []
    skipped: dict[str, int] = {}
    for scene in SCENES:
        rng = np.random.default_rng(seed)
        errs: dict[tuple[str, str, str], list[float]] = {}
        ms: dict[tuple[str, str], list[float]] = {}
        sig: dict[tuple[str, str, str], list[float]] = {}  # (sigma, within 2 sigma)
        for trial in range(trials):
            kind = SIGNALS[trial % len(SIGNALS)]
            for _ in range(20):
                mic, src = scene.sample_positions(rng)
                yaw = float(rng.uniform(-math.pi, math.pi))
                try:
                    omni, cardioid = _record(
                        scene, geometry, yaw, mic, src, _signal(kind, rng), rng
                    )
                    break
                # pyroomacoustics fails when no image source up to max_order is
                # visible from some capsule (deep behind the doorway wall): redraw.
                except ValueError:
                    skipped[scene.name] = skipped.get(scene.name, 0) + 1
            else:
                raise RuntimeError(f"{scene.name}: no audible source position found")
            truths = {"source": _bearing(mic, src)}
            if scene.name == "through a doorway":
                truths["doorway"] = _bearing(mic, DOOR)
            for name, capsule, fn in estimators:
                window = cardioid if capsule == "cardioid" else omni
                t0 = time.perf_counter()
                est = fn(window)
                ms.setdefault((name, capsule), []).append(1000 * (time.perf_counter() - t0))
                for truth_name, truth in truths.items():
                    err = math.pi if est is None else angular_error(est.angle + yaw, truth)
                    sigma = math.pi if est is None else est.sigma
                    for group in (kind, "all"):
                        key = (name, capsule, f"{truth_name}/{group}")
                        errs.setdefault(key, []).append(math.degrees(err))
                        sig.setdefault(key, []).append(math.degrees(sigma))
        for (name, capsule, what), values in errs.items():
            truth_name, group = what.split("/")
            sigmas = np.asarray(sig[(name, capsule, what)])
            rows.append(
                {
                    "scene": scene.name,
                    "estimator": name,
                    "capsules": capsule,
                    "truth": truth_name,
                    "signal": group,
                    "n": len(values),
                    "sigma": float(np.median(sigmas)),
                    "within_2sigma": float(np.mean(np.asarray(values) <= 2 * sigmas)),
                    "median": float(np.median(values)),
                    "p90": float(np.percentile(values, 90)),
                    "ms": float(np.median(ms[(name, capsule)])),
                    "redrawn": skipped.get(scene.name, 0),
                }
            )
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| scene | estimator | capsules | error vs | signal | n | median ° | p90 ° "
        "| median sigma ° | within 2 sigma | ms/call |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['estimator']} | {r['capsules']} | {r['truth']} | {r['signal']} "
            f"| {r['n']} | {r['median']:.1f} | {r['p90']:.1f} | {r['sigma']:.1f} "
            f"| {r['within_2sigma']:.2f} | {r['ms']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30, help="recordings per scene")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--radius", type=float, default=0.045, help="array radius, metres")
    parser.add_argument(
        "--all-signals",
        action="store_true",
        help="one row per signal type as well as the pooled row",
    )
    args = parser.parse_args(argv)
    try:
        import pyroomacoustics  # noqa: F401
    except ImportError as exc:
        raise SystemExit(
            "pyroomacoustics is needed: pip install pyroomacoustics (extra 'acoustics')"
        ) from exc
    rows = run(args.trials, args.seed, args.radius)
    if not args.all_signals:
        rows = [r for r in rows if r["signal"] == "all"]
    print(
        f"{args.trials} recordings per scene, 4 mics on a {args.radius * 100:.1f} cm-radius "
        f"circle, {RATE} Hz, {WINDOW_S:.0f} s windows, seed {args.seed}"
    )
    print(format_table(rows))


if __name__ == "__main__":
    main()
