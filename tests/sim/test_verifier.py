"""The simulated verifier's error model: misses by view quality, view-stable decoys."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from robot_app.demo import demo_episode, example_scene_path
from sim_backend import camera
from sim_backend.raster import rasterize
from sim_backend.scene import load_scene
from sim_backend.world import SimSettings, SimWorld, VerifierModel


def test_misses_are_rare_at_a_good_view_and_rise_as_it_worsens() -> None:
    m = VerifierModel()
    good = m.p_miss(0.06, 2.0, 0.0)
    assert good <= 0.05
    assert m.p_miss(0.02, 2.0, 0.0) > good + 0.3  # half the good-view share
    assert m.p_miss(0.06, 5.0, 0.0) > good  # farther
    assert m.p_miss(0.06, 2.0, 0.5) > good  # half hidden


def _world(seed: int, settings: SimSettings | None = None) -> SimWorld:
    scene = load_scene(example_scene_path())
    ep = replace(demo_episode(False, 8), seed=seed)
    return SimWorld(scene, ep, settings, grid=rasterize(scene, 0.05))


def test_a_decoy_says_the_same_from_about_the_same_side() -> None:
    # Always fooled the first time, never afterwards: only fresh draws can differ.
    model = VerifierModel(p_decoy=1.0, p_decoy_fresh=0.0)
    w = _world(3, SimSettings(verifier=model))
    decoy = camera.Item("candle_x", "candle", (5.0, 5.0), (0.1, 0.1), 0.3, 0.0)

    def from_(bearing_deg: float, dist: float) -> bool:
        a = math.radians(bearing_deg)
        w.x, w.y = 5.0 + dist * math.cos(a), 5.0 + dist * math.sin(a)
        return w._decoy_says_yes(decoy)

    assert from_(0.0, 3.0)
    # Within 45° and 1 m of that view: the same verdict, however many looks.
    assert all(from_(b, d) for b, d in ((10.0, 3.0), (40.0, 2.5), (-30.0, 3.8), (5.0, 2.2)))
    # A clearly different side, or much closer: a fresh draw (here always "no").
    assert not from_(120.0, 3.0)
    assert not from_(0.0, 1.0)


@pytest.mark.parametrize("p", [0.0, 1.0])
def test_decoy_rates_are_the_models(p: float) -> None:
    w = _world(4, SimSettings(verifier=VerifierModel(p_decoy=p, p_decoy_fresh=p)))
    decoy = camera.Item("tv_x", "tv", (5.0, 5.0), (1.0, 0.2), 1.0, 0.0)
    w.x, w.y = 7.0, 5.0
    assert w._decoy_says_yes(decoy) is (p == 1.0)
