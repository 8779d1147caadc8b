"""How long the simulator takes to render what the robot senses.

    python -m sim_backend.bench.render [--frames 200] [--windows 30] [--scene PATH]

Prints medians (and 90th percentiles) over random free poses in the example
home: one 160x120 RGB-D frame with a fallen person and a fire added, the
"source visible" test (two renders), one 4 s four-mic audio window with a fall
and two distractors, and the pseudo-truth direction (first call per source,
which builds its distance field, and cached).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sim_backend.acoustics import AcousticModel, Emission, pseudo_truth_direction
from sim_backend.camera import CameraModel, CameraScene, Item, item_in_view, render
from sim_backend.raster import rasterize
from sim_backend.scene import load_scene

Pose3 = tuple[float, float, float]
DEFAULT_SCENE = Path(__file__).parent / "homes" / "example_home.json"


def _timed(fn: Callable[[], object]) -> float:
    t = time.perf_counter()
    fn()
    return (time.perf_counter() - t) * 1e3


def _timed_each(fn: Callable[[Pose3], object], poses: list[Pose3]) -> list[float]:
    out = []
    for p in poses:
        t = time.perf_counter()
        fn(p)
        out.append((time.perf_counter() - t) * 1e3)
    return out


def _report(name: str, ms: list[float]) -> None:
    arr = np.array(ms)
    med, p90 = np.median(arr), np.percentile(arr, 90)
    print(f"{name:<44} median {med:7.2f} ms   p90 {p90:7.2f} ms   n={arr.size}")


def main(scene_path: Path, frames: int, windows: int, seed: int) -> None:
    from sim_backend.sound_sources import render_source

    scene = load_scene(scene_path)
    grid = rasterize(scene, 0.05)
    rng = np.random.default_rng(seed)
    free = np.argwhere(grid.free_for(0.2))
    poses: list[Pose3] = []
    for k in rng.choice(len(free), size=max(frames, windows), replace=True):
        x, y = grid.to_world((int(free[k][0]), int(free[k][1])))
        poses.append((x, y, float(rng.uniform(-math.pi, math.pi))))

    cam = CameraModel()
    person = Item("person", "person", (2.0, 6.3), (1.7, 0.5), 0.3, 0.2)
    fire = Item("fire", "fire", (1.0, 9.1), (0.5, 0.4), 0.6, base=0.92)
    prep_ms = _timed(lambda: CameraScene.prepare(scene))
    render(scene, grid, poses[0], [person, fire], cam)  # warm the per-camera ray tables
    cam_ms = _timed_each(lambda p: render(scene, grid, p, [person, fire], cam), poses[:frames])
    print(f"scene {scene.name!r}: {len(scene.rooms)} rooms, {len(scene.objects)} objects")
    print(f"{'camera: prepare scene (once)':<44} {prep_ms:7.2f} ms")
    _report(f"camera: {cam.width}x{cam.height} RGB-D + semantic frame", cam_ms)
    view_ms = _timed_each(lambda p: item_in_view(scene, grid, p, person, cam), poses[:frames])
    _report("camera: item_in_view (source visible test)", view_ms)

    model = AcousticModel()
    source = (2.0, 8.0)
    fall = render_source("person_fall", model.rate, rng)
    distractors = [
        Emission(render_source("door_slam", model.rate, rng), (10.5, 2.0), 1.0, -6.0, "door_slam"),
        Emission(render_source("tv", model.rate, rng, duration=4.0), (2.5, 0.8), 0.0, -12.0, "tv"),
    ]
    sources = [Emission(fall, source, 0.5), *distractors]
    first_ms = _timed(
        lambda: model.render_at_robot(scene, grid, sources, poses[0], (0.0, 4.0), rng)
    )
    audio_ms = _timed_each(
        lambda p: model.render_at_robot(scene, grid, sources, p, (0.0, 4.0), rng), poses[:windows]
    )
    print(f"{'audio: first 4 s window (builds sound grid)':<44} {first_ms:7.2f} ms")
    _report(f"audio: 4 s x {model.channels} mics, 3 sources", audio_ms)

    radius = 0.2
    new_src = (3.0, 7.8)
    cold = _timed(lambda: pseudo_truth_direction(grid, new_src, (poses[0][0], poses[0][1]), radius))
    warm = _timed_each(
        lambda p: pseudo_truth_direction(grid, new_src, (p[0], p[1]), radius), poses[:windows]
    )
    print(f"{'pseudo-truth direction: new source':<44} {cold:7.2f} ms")
    _report("pseudo-truth direction: cached source", warm)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--scene", type=Path, default=DEFAULT_SCENE)
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--windows", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.scene, args.frames, args.windows, args.seed)
