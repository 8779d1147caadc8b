"""Measure the direction error of SRP-PHAT on the benchmark's rendered audio.

    python -m sim_backend.bench.direction_error --episodes FILE [--limit 120]

For each episode, at its start pose, the first listen window is rendered at the
robot's four microphones and SRP-PHAT estimates the direction of arrival; the
error is taken against the pseudo-truth direction (the doorway on the shortest
path, the source itself in the same room). Prints the median and 90th-percentile
error and the von Mises concentration with the same mean resultant length, the
default spread of the benchmark's ``noisy`` direction.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.special import i0, i1

from interfaces.angles import wrap
from sim_backend.episode import load_episodes
from sim_backend.scene import load_scene
from sim_backend.world import SimSettings, SimWorld


def kappa_for(r: float) -> float:
    """The von Mises concentration whose mean resultant length is ``r``."""
    lo, hi = 1e-3, 500.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if i1(mid) / i0(mid) < r:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def measure(episodes_file: Path, limit: int) -> dict[str, float]:
    eps = load_episodes(episodes_file)
    base = episodes_file.resolve().parent
    step = max(1, len(eps) // limit)
    errors = []
    for ep in eps[::step][:limit]:
        scene = load_scene(ep.scene_path(base))
        exact = SimWorld(scene, ep, replace(SimSettings(), direction="exact"))
        est = SimWorld(scene, ep, replace(SimSettings(), direction="estimated"), grid=exact.grid)
        exact.step("listen")
        est.step("listen")
        _, h_true = exact.listen()
        _, h_est = est.listen()
        if h_true.privileged_direction is None or h_est.privileged_direction is None:
            continue
        errors.append(wrap(h_est.privileged_direction - h_true.privileged_direction))
    e = np.asarray(errors)
    r = float(np.hypot(np.mean(np.cos(e)), np.mean(np.sin(e))))
    return {
        "n": float(len(e)),
        "median_deg": float(np.degrees(np.median(np.abs(e)))),
        "p90_deg": float(np.degrees(np.percentile(np.abs(e), 90))),
        "resultant": r,
        "kappa": kappa_for(r),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim_backend.bench.direction_error")
    p.add_argument("--episodes", type=Path, required=True)
    p.add_argument("--limit", type=int, default=120)
    args = p.parse_args(argv)
    m = measure(args.episodes, args.limit)
    print(
        f"n={m['n']:.0f} median {m['median_deg']:.1f}° p90 {m['p90_deg']:.1f}° "
        f"R={m['resultant']:.3f} kappa={m['kappa']:.2f} "
        f"(von Mises circular sd {math.degrees(math.sqrt(-2 * math.log(m['resultant']))):.0f}°)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
