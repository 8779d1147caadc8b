"""The audio corpus: labels from paths, a split by package, reserved packages kept out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim_backend.bench import audio_corpus as corpus
from sim_backend.bench import audio_synth as synth
from sim_backend.bench import train_audio as ta


def test_reserved_packages_are_never_in_the_corpus() -> None:
    assert not corpus.RESERVED & set(corpus.PACKAGES)
    with pytest.raises(ValueError, match="reserved"):
        corpus.fetch(Path("/nonexistent"), ["openarena-data"])


def test_every_split_is_whole_packages() -> None:
    splits = set(corpus.PACKAGES.values())
    assert splits == {"train", "val", "test"}


@pytest.mark.parametrize(
    ("pkg", "path", "cls"),
    [
        ("megaglest-data", "techs/megapack/commondata/sounds/swordman_die2.wav", "scream"),
        ("megaglest-data", "techs/megapack/commondata/sounds/cow_die1.wav", None),
        ("megaglest-data", "techs/megapack/commondata/sounds/archer_ack3.wav", "speech"),
        ("ufoai-sound", "base/0snd.pk3.x/sound/misc/breakglass01.ogg", "glass"),
        ("ufoai-sound", "base/0snd.pk3.x/sound/civilians/civfemscream01a.ogg", "scream"),
        ("warmux-data", "sound/default/misc/box_hitting_ground.ogg", "impact"),
        ("naev-data", "usr/share/games/naev/dat/snd/music/ambient1.ogg", "music"),
        ("klettres-data", "usr/share/klettres/data/en/alpha/a.ogg", "speech"),
        ("naev-data", "usr/share/games/naev/dat/snd/sounds/laser.ogg", "other"),
        ("lugaru-data", "usr/share/games/lugaru/Sounds/Land1.ogg", "impact"),
        ("lugaru-data", "usr/share/games/lugaru/Sounds/BarkGrowl.ogg", None),
        ("minetest-data", "mods/default/sounds/default_break_glass.2.ogg", "glass"),
        ("minetest-data", "mods/default/sounds/default_place_node_hard.1.ogg", None),
        ("scorched3d-data", "data/wav/misc/scream3.wav", "scream"),
        ("scorched3d-data", "data/wav/misc/cows.wav", None),
    ],
)
def test_labels_from_paths(pkg: str, path: str, cls: str | None) -> None:
    assert corpus.label_for(pkg, path) == cls


def test_decode_resamples_to_16k_mono(tmp_path: Path) -> None:
    sf = pytest.importorskip("soundfile")
    t = np.arange(44100) / 44100
    sf.write(tmp_path / "a.wav", np.stack([np.sin(2 * np.pi * 440 * t)] * 2, axis=1), 44100)
    x = corpus.decode(tmp_path / "a.wav", max_s=10.0)
    assert x is not None and x.dtype == np.float32 and abs(x.size - 16000) <= 1
    (tmp_path / "b.wav").write_bytes(b"junk")
    assert corpus.decode(tmp_path / "b.wav", 10.0) is None


def test_alarm_patterns_and_rooms() -> None:
    pytest.importorskip("pyroomacoustics")
    from pyroomacoustics.experimental import measure_rt60

    rng = np.random.default_rng(0)
    # T4's 5 s pause means some 4 s windows hold no pulse: they are labelled so.
    draws = [synth.alarm("co", rng) for _ in range(12)]
    assert all(x.shape == (64000,) for x, _ in draws)
    assert any(ok for _, ok in draws) and not all(ok for _, ok in draws)
    for x, ok in draws:
        assert (float(np.max(np.abs(x))) > 0.1) == ok
    for rt in (0.3, 0.9):
        h = synth.room_response(rng, rt)
        assert abs(measure_rt60(h.astype(float), fs=16000) - rt) < 0.15 * rt + 0.05


def test_training_windows_are_deterministic() -> None:
    pools = ta.Pools()
    rng = np.random.default_rng(1)
    for _ in range(3):
        pools.add("speech", rng.standard_normal(16000).astype(np.float32) * 0.1, "x")
        pools.add("music", rng.standard_normal(40000).astype(np.float32) * 0.1, "x")
        pools.add("other", rng.standard_normal(8000).astype(np.float32) * 0.1, "x")
    a = ta.make_set(6, pools, [], seed=3, desc="t", workers=1)
    b = ta.make_set(6, pools, [], seed=3, desc="t", workers=1)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[0].shape == (6, 2, 64, 200) and (a[1].sum(axis=1) > 0).all()


def test_thresholds_keep_the_recall_floor() -> None:
    # Negatives: everyday sound scoring up to 0.9 now and then (two windows in a row).
    neg = np.full(3600, 0.1)
    neg[100:102] = 0.9
    neg[2000:2002] = 0.6
    loud = np.linspace(0.95, 0.99, 50)  # events the model hears well
    # The false-trigger target alone: above 0.9, where nothing triggers.
    assert ta.pick_threshold(neg, loud, fph=0.5, recall_floor=0.7) > 0.9
    # Events scoring 0.4-0.6: the floor caps the threshold so 70 % are still found,
    # even though it lets the 0.6 stretch of everyday sound through.
    quiet = np.linspace(0.4, 0.6, 50)
    t = ta.pick_threshold(neg, quiet, fph=0.5, recall_floor=0.7)
    assert np.mean(quiet >= t) >= 0.7
    assert t <= 0.6
    # Without a floor the class goes deaf (every event under the threshold).
    assert np.mean(quiet >= ta.pick_threshold(neg, quiet, fph=0.5, recall_floor=0.0)) == 0.0
    assert ta.pick_threshold(neg, np.full(10, 0.05), 0.5, 0.7) == ta.LOWEST_THRESHOLD


def test_the_recall_floor_costs_a_few_false_triggers_at_most() -> None:
    neg = np.full(3600, 0.1)
    for k in range(10):  # ten stretches an hour at 0.45: ten false triggers at 0.45
        neg[300 * k + 50 : 300 * k + 52] = 0.45
    events = np.linspace(0.35, 0.6, 50)
    t = ta.pick_threshold(neg, events, fph=0.5, recall_floor=0.7, max_fph=3.0)
    assert t > 0.45  # the floor would want ~0.42; three an hour is the most it may cost
    assert ta.triggers_per_hour(neg, t) <= 3.0
