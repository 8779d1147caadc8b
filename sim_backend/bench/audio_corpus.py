"""The sound-event corpus: real recordings from Debian packages, labelled and split.

``home-emergency train audio`` and ``eval audio`` build it the same way:

1. ``apt-get download`` each package in :data:`PACKAGES` and unpack it with
   ``dpkg-deb -x`` (and the zip archives some games keep their sounds in);
2. label every audio file from its path (:func:`label_for`: a game's "male_die"
   is a scream, a spoken-letters package is speech, a "soundtrack" folder is
   music, and so on; files the rules cannot name with confidence are left out);
3. decode to 16 kHz mono (``soundfile``: Ogg Vorbis, WAV, FLAC, MP3), long files
   cut to an excerpt, and cache one ``.npz`` per package.

The split is by source package, never by clip: a game's voice actor or a
composer is in one split only. ``test`` packages are for ``eval audio`` only;
``val`` chooses the trigger thresholds; ``train`` fits the weights. The
packages named in :data:`RESERVED` are kept for an independent evaluation and
are never fetched.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import signal

RATE = 16000
AUDIO_EXT = (".wav", ".ogg", ".oga", ".flac", ".mp3")

# Never fetched: an independent evaluation corpus is drawn from these.
RESERVED: frozenset[str] = frozenset(
    {
        "asterisk-core-sounds-en-wav",
        "asterisk-core-sounds-fr-wav",
        "asterisk-moh-opsound-wav",
        "fillets-ng-data",
        "fillets-ng-data-nl",
        "tuxpaint-stamps-default",
        "openarena-data",
        "deepin-sound-theme",
        "yaru-theme-sound",
        "sound-icons",
        "wesnoth-1.16-data",
        "hedgewars-data",
        "colobot-common-sounds",
        "heroes-sound-effects",
        "pingus-data",
        "frozen-bubble-data",
        "gcompris-qt-data",
        "openttd-opensfx",
        "teeworlds-data",
    }
)

# package -> split. Each split has speech, music, screams and everyday sounds.
PACKAGES: dict[str, str] = {
    # train
    "megaglest-data": "train",
    "klettres-data": "train",
    "supertux-data": "train",
    "widelands-data": "train",
    "hydrogen-drumkits": "train",
    "sonic-pi-samples": "train",
    "lmms-common": "train",
    "xmoto-data": "train",
    "freeorion-data": "train",
    "pinball-data": "train",
    "freeciv-data": "train",
    "chromium-bsu-data": "train",
    "ri-li-data": "train",
    "granatier": "train",
    "sound-theme-freedesktop": "train",
    # foley with real impacts (bodies landing, thuds), glass and screams
    "lugaru-data": "train",
    "minetest-data": "train",
    "scorched3d-data": "train",
    # val: thresholds are chosen here
    "cube2-data": "val",
    "btanks-data": "val",
    "lincity-ng-data": "val",
    "freedink-data": "val",
    "extremetuxracer-data": "val",
    "endless-sky-data": "val",
    "tuxtype-data": "val",
    "alsa-utils": "val",
    "freedroidrpg-data": "val",
    "warzone2100-data": "val",
    # test: eval audio only
    "ufoai-sound": "test",
    "flare-game": "test",
    "ktuberling-data": "test",
    "naev-data": "test",
    "warmux-data": "test",
    "oxygen-sounds": "test",
}
assert not RESERVED & set(PACKAGES), "a reserved package is in the corpus"

CLASSES: tuple[str, ...] = (
    "impact",
    "glass",
    "smoke_alarm",
    "co_alarm",
    "scream",
    "shout",
    "speech",
    "music",
    "other",
)

# Whole packages of one kind of sound.
_PACKAGE_CLASS = {"klettres-data": "speech", "ktuberling-data": "speech", "alsa-utils": "speech"}

_HUMAN = (
    r"(archer|archmage|axe_thrower|battlemage|guard|horseman|initiate|princess|shaman|"
    r"spearman|stickfighter|summoner|swordman|technician|valkyrie|warrior|worker)"
)

# (package regex, path regex, class or None to leave the file out), first match wins.
_RULES: tuple[tuple[str, str, str | None], ...] = (
    # screams, pain and death cries of people
    ("megaglest", _HUMAN + r"_die", "scream"),
    ("megaglest", r"_die\d*\.", None),  # animals, monsters, machines
    ("freedroidrpg", r"influencer_scream", "scream"),
    ("freedroidrpg", r"death_sound", None),  # robots
    ("warmux", r"voices/.*(death|injured)", "scream"),
    ("flare", r"/(male|female)_(die|hit)", "scream"),
    ("flare", r"enemies/", None),  # monsters
    ("cube2", r"aard/(pain|die)", "scream"),
    ("ufoai", r"(soldiers|civilians)/", "scream"),
    ("ufoai", r"aliens/", None),
    ("btanks", r"(kamikaze-scream|deadman)", "scream"),
    ("freedink", r"wscream", "scream"),
    ("warzone2100", r"scream", "scream"),
    ("scorched3d", r"misc/scream", "scream"),
    # glass breaking
    ("minetest", r"break_glass", "glass"),
    ("freedroidrpg", r"glass_break", "glass"),
    ("supertux", r"(crystallo-shatter|icecrash)", "glass"),
    ("ufoai", r"breakglass", "glass"),
    # impacts: things and people hitting the floor, heavy drops, crashes
    ("warmux", r"(box_hitting_ground|anvil_collision)", "impact"),
    ("freedroidrpg", r"(item_drop|drop_book|drop_sword|swing_then_hit)", "impact"),
    ("flare", r"(inventory_(heavy|wood|metal|object|book)|falling_rocks)", "impact"),
    ("cube2", r"aard/land", "impact"),
    ("supertux", r"/(thud|fall|brick|stomp|squish|flop)\.", "impact"),
    ("ufoai", r"break(wood|metal)", "impact"),
    ("freedink", r"/(punch|bhit)\.", "impact"),
    ("extremetuxracer", r"tree_hit", "impact"),
    ("lugaru", r"/(land\d?|thud|heavyimpact|staffbody)\.", "impact"),
    ("scorched3d", r"explosions/(thud|bhit)\.", "impact"),
    # animals, and block sounds that are half impact, half scrape
    ("lugaru", r"/(bark|growl|rabbit|snarl|hawk|alarm)", None),
    ("minetest", r"(_dig|_dug|_place|footstep|player_damage)", None),
    ("scorched3d", r"misc/(cows|dog|moo|sheep|rooster|wolf|bats|bird|gull|frogs)", None),
    ("scorched3d", r"explosions/bee", None),
    # shouts: war cries and taunts
    ("flare", r"warcry", "shout"),
    ("warzone2100", r"/taunts/", "shout"),
    ("megaglest", r"_attack", None),  # weapon sounds and grunts, mixed
    # speech: voice lines, spoken messages
    ("megaglest", _HUMAN + r"_(ack|select)", "speech"),
    ("megaglest", r"_(ack|select)\d*\.", None),
    ("freedroidrpg", r"(voice_samples|tux_ingame_comments)", "speech"),
    ("freedroidrpg", r"bot_sounds", None),
    ("flare", r"npcs/", "speech"),
    (
        "warzone2100",
        r"/(tutorial|memressp|vtoltalk|proxmessages|countdown|coltive|nexus|"
        r"trnsppil|multi)/|sequenceaudio/",
        "speech",
    ),
    ("supertux", r"/speech/", "speech"),
    # music
    ("", r"(/music/|/tunes/|/titles/|soundtrack|/songs/|/music)", "music"),
    ("sonic-pi", r"/loop_", "music"),
    ("freeorion", r"artificial_intelligence", "music"),
    ("freedink", r"/sound/\d+\.", "music"),
    ("freedink", r"/(denube|lovin)\.", "music"),
    ("warmux", r"voices/", None),
)


def label_for(package: str, path: str) -> str | None:
    """The class of one file of ``package`` from its path, or None to leave it out."""
    if package in _PACKAGE_CLASS:
        return _PACKAGE_CLASS[package]
    p = path.lower()
    for pkg_re, path_re, cls in _RULES:
        if pkg_re and not package.startswith(pkg_re):
            continue
        if re.search(path_re, p):
            return cls
    return "other"


@dataclass(frozen=True)
class Recording:
    package: str
    path: str  # relative to the package's unpacked root
    label: str
    split: str


def fetch(data_dir: Path, packages: Iterable[str], log: Callable[[str], None] = print) -> None:
    """Download and unpack the packages not yet under ``data_dir/x``."""
    debs = data_dir / "debs"
    debs.mkdir(parents=True, exist_ok=True)
    for pkg in packages:
        if pkg in RESERVED:
            raise ValueError(f"{pkg} is reserved for an independent evaluation")
        root = data_dir / "x" / pkg
        if (root / ".done").exists():
            continue
        if not list(debs.glob(f"{pkg}_*.deb")):
            if shutil.which("apt-get") is None:
                raise RuntimeError(f"apt-get is needed to fetch {pkg}")
            log(f"apt-get download {pkg}")
            subprocess.run(["apt-get", "download", pkg], cwd=debs, check=True, capture_output=True)
        deb = sorted(debs.glob(f"{pkg}_*.deb"))[-1]
        root.mkdir(parents=True, exist_ok=True)
        subprocess.run(["dpkg-deb", "-x", str(deb), str(root)], check=True)
        # Some games keep their sounds in zip archives (.pk3, .wz).
        for arc in [*root.rglob("*.pk3"), *root.rglob("*.wz")]:
            with zipfile.ZipFile(arc) as z:
                members = [m for m in z.namelist() if m.lower().endswith(AUDIO_EXT)]
                z.extractall(arc.with_name(arc.name + ".x"), members)
        (root / ".done").write_text(deb.name + "\n")


def scan(data_dir: Path) -> list[Recording]:
    """Every labelled audio file of the unpacked packages, sorted (deterministic)."""
    out: list[Recording] = []
    for pkg, split in sorted(PACKAGES.items()):
        root = data_dir / "x" / pkg
        if not root.is_dir():
            continue
        for f in sorted(root.rglob("*")):
            if f.suffix.lower() not in AUDIO_EXT or not f.is_file():
                continue
            rel = str(f.relative_to(root))
            cls = label_for(pkg, rel)
            if cls is not None:
                out.append(Recording(pkg, rel, cls, split))
    return out


def decode(path: Path, max_s: float, start_frac: float = 0.1) -> NDArray[np.float32] | None:
    """16 kHz mono float32; a file longer than ``max_s`` keeps an excerpt past its start."""
    import soundfile as sf

    try:
        info = sf.info(str(path))
        n_in = int(info.frames)
        rate = int(info.samplerate)
        keep = int(max_s * rate)
        start = int(start_frac * n_in) if n_in > keep else 0
        x, rate = sf.read(
            str(path), start=start, frames=min(keep, n_in - start), dtype="float64", always_2d=True
        )
    except Exception:  # libsndfile raises RuntimeError/LibsndfileError/ValueError
        return None
    if x.size == 0:
        return None
    mono = x.mean(axis=1)
    if rate != RATE:
        g = int(np.gcd(int(rate), RATE))
        mono = signal.resample_poly(mono, RATE // g, int(rate) // g)
    if not np.all(np.isfinite(mono)) or float(np.max(np.abs(mono))) < 1e-4:
        return None
    out: NDArray[np.float32] = mono.astype(np.float32)
    return out


@dataclass
class PackageAudio:
    """The decoded clips of one package, with their labels and paths."""

    package: str
    split: str
    clips: list[NDArray[np.float32]]
    labels: list[str]
    paths: list[str]

    def seconds(self) -> float:
        return float(sum(c.size for c in self.clips)) / RATE


def load_package(
    data_dir: Path, package: str, recordings: list[Recording], max_s: float
) -> PackageAudio:
    """Decode (or read from the cache) one package's labelled clips."""
    cache = data_dir / "cache" / f"{package}-{int(max_s)}s.npz"
    recs = [r for r in recordings if r.package == package]
    split = PACKAGES[package]
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        flat, offs = z["audio"], z["offsets"]
        clips = [
            (flat[offs[i] : offs[i + 1]].astype(np.float32) / 32767.0) for i in range(len(offs) - 1)
        ]
        return PackageAudio(
            package, split, clips, [str(x) for x in z["labels"]], [str(x) for x in z["paths"]]
        )
    clips, labels, paths = [], [], []
    root = data_dir / "x" / package
    for r in recs:
        x = decode(root / r.path, max_s)
        if x is None:
            continue
        clips.append(x)
        labels.append(r.label)
        paths.append(r.path)
    cache.parent.mkdir(parents=True, exist_ok=True)
    offs = np.cumsum([0] + [c.size for c in clips]).astype(np.int64)
    flat = np.concatenate(clips) if clips else np.zeros(0, np.float32)
    np.savez(
        cache,
        audio=np.clip(flat * 32767.0, -32767, 32767).astype(np.int16),
        offsets=offs,
        labels=np.array(labels, dtype=str),
        paths=np.array(paths, dtype=str),
    )
    return PackageAudio(package, split, clips, labels, paths)


def licences(data_dir: Path) -> dict[str, str]:
    """Each package's licence names, read from its Debian copyright file."""
    out: dict[str, str] = {}
    for pkg in sorted(PACKAGES):
        cands = list((data_dir / "x" / pkg / "usr/share/doc").glob("*/copyright"))
        if not cands:
            continue
        text = cands[0].read_text(encoding="utf-8", errors="replace")
        names = sorted({m.strip() for m in re.findall(r"^License:\s*(.+)$", text, re.M)})
        out[pkg] = ", ".join(names) if names else "see copyright file"
    return out
