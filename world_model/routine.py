"""Learning where the person is by time of day: P(Ag | r, hour).

The given activity heatmap is a Dirichlet prior with ``prior_strength`` pseudo-
sightings per hour; the robot's own sightings are added as counts, spread over
neighbouring hours by a circular Gaussian (a dinner at 18:10 says something about
17:50). A room just checked and found empty is lowered at once, and that
reduction fades over minutes: people move.

Sightings live in an embedded SQLite database (WAL mode) so they survive
restarts and can be inspected with any SQLite client.
"""

from __future__ import annotations

import io
import math
import sqlite3
import threading
from collections.abc import Mapping, Sequence
from datetime import datetime, tzinfo
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo

import numpy as np
import pydantic
from numpy.typing import NDArray
from pydantic import Field

from interfaces.files import atomic_write_bytes
from interfaces.validation import Document, StrictFloat, StrictInt, StrictStr

DB_VERSION = 1
HOURS = 24

Heatmap = Mapping[int, Mapping[str, float]] | Mapping[str, float]


class RoutineError(RuntimeError):
    """The routine database cannot be used (corrupt, wrong format, newer version)."""


class RoutineSettings(Document):
    """Knobs of the routine model."""

    prior_strength: StrictFloat = Field(default=20.0, gt=0, le=1e6)
    """Pseudo-sightings per hour the heatmap is worth."""
    hour_sigma: StrictFloat = Field(default=1.0, ge=0.05, le=12, json_schema_extra={"unit": "h"})
    """How far a sighting spreads to neighbouring hours."""
    checked_factor: StrictFloat = Field(default=0.1, ge=0, le=1)
    """P(Ag | r) multiplier right after r was seen empty."""
    checked_decay_min: StrictFloat = Field(
        default=15.0, gt=0, le=24 * 60, json_schema_extra={"unit": "min"}
    )
    """Minutes for that reduction to fade by 1/e."""
    floor: StrictFloat = Field(default=1e-3, gt=0, lt=0.5)
    """No room ever drops to exactly zero."""
    timezone: StrictStr = Field(default="local", max_length=64)
    """"local" or an IANA name ("UTC", "Europe/Berlin")."""
    half_life_days: StrictFloat = Field(
        default=0.0, ge=0, le=3650, json_schema_extra={"unit": "days"}
    )
    """> 0: a sighting counts half as much this much later; 0 = never forget."""
    min_sightings: StrictInt = Field(default=20, ge=0, le=1_000_000)
    """The running robot's learned heatmap replaces the given one from this many sightings."""
    retention_days: StrictFloat = Field(
        default=90.0, ge=0, le=36_500, json_schema_extra={"unit": "days"}
    )
    """Observations (and acknowledged alerts) older than this are deleted; 0 = kept."""

    @pydantic.field_validator("timezone")
    @classmethod
    def _known_zone(cls, name: str) -> str:
        if name != "local":
            try:
                ZoneInfo(name)
            except (KeyError, ValueError, OSError) as exc:
                raise ValueError(f"unknown time zone {name!r}") from exc
        return name


class RoutineModel:
    """Where the person tends to be, per hour, learned on top of a prior heatmap."""

    def __init__(
        self,
        db_path: str | Path,
        room_ids: Sequence[str],
        prior_heatmap: Heatmap | None = None,
        settings: RoutineSettings | None = None,
    ) -> None:
        if not room_ids:
            raise ValueError("room_ids: expected at least one room")
        self.room_ids = tuple(room_ids)
        self.settings = settings or RoutineSettings()
        self._tz: tzinfo | None = (
            None if self.settings.timezone == "local" else ZoneInfo(self.settings.timezone)
        )
        self.prior = _prior_array(prior_heatmap, self.room_ids, self.settings.floor)
        self.db_path = Path(db_path)
        self._lock = threading.Lock()
        self._db = self._open()
        # Learned counts, weighted relative to the latest sighting when forgetting is on.
        self._counts = np.zeros((HOURS, len(self.room_ids)))
        self._latest = -math.inf
        self._load_counts()

    # --- recording --------------------------------------------------------------

    def record_sighting(self, t: float, room: str) -> None:
        """The person was seen in ``room`` at Unix time ``t``."""
        self._insert(t, room, True)
        with self._lock:
            self._count(t, room)

    def record_checked_empty(self, t: float, room: str) -> None:
        """``room`` was looked over at ``t`` and nobody was there."""
        self._insert(t, room, False)

    def forget(self, before: float | None = None) -> int:
        """Delete observations older than Unix time ``before`` (all when None); how many went."""
        with self._lock, self._db:
            if before is None:
                n = self._db.execute("DELETE FROM observations").rowcount
            else:
                n = self._db.execute("DELETE FROM observations WHERE t < ?", (before,)).rowcount
            self._counts[:] = 0.0
            self._latest = -math.inf
        self._load_counts()
        if n:
            with self._lock:
                self._db.execute("VACUUM")  # deleted rows must not linger in the file
        return int(n)

    # --- queries ----------------------------------------------------------------

    def hour_of(self, t: float) -> float:
        """Hour of day (0–24, fractional) of Unix time ``t`` in the configured zone."""
        d = datetime.fromtimestamp(t, self._tz)
        return d.hour + d.minute / 60.0 + d.second / 3600.0

    def p_agent(self, hour: float, now: float | None = None) -> dict[str, float]:
        """P(Ag | r) at ``hour`` (0–24); with ``now``, rooms seen empty lately are lowered."""
        p = self._p_hour(hour)
        if now is not None:
            p = p * self._checked_factors(now)
            p = p / p.sum()
        return {r: float(v) for r, v in zip(self.room_ids, p, strict=True)}

    def p_agent_array(self, hour: float, now: float | None = None) -> NDArray[np.float64]:
        """:meth:`p_agent` as an array in ``room_ids`` order."""
        d = self.p_agent(hour, now)
        return np.array([d[r] for r in self.room_ids])

    def heatmap(self) -> NDArray[np.float64]:
        """(24, rooms): P(Ag | r) at each full hour, without short-term reductions."""
        return np.stack([self._p_hour(float(h)) for h in range(HOURS)])

    def sightings(self) -> int:
        with self._lock:
            row = self._db.execute("SELECT COUNT(*) FROM observations WHERE seen = 1").fetchone()
        return int(row[0])

    def table(self) -> str:
        """Text table (hours × rooms, percent) for ``home-emergency routine show``."""
        hm = self.heatmap()
        width = max(6, *(len(r) for r in self.room_ids))
        head = "hour  " + " ".join(f"{r:>{width}}" for r in self.room_ids)
        lines = [head, "-" * len(head)]
        for h in range(HOURS):
            best = int(np.argmax(hm[h]))
            cells = [
                f"{100 * v:>{width - 1}.1f}{'*' if i == best else ' '}" for i, v in enumerate(hm[h])
            ]
            lines.append(f"{h:02d}:00 " + " ".join(cells))
        lines.append(f"({self.sightings()} sightings learned; * = most likely room)")
        return "\n".join(lines)

    def plot(self, path: str | Path) -> None:
        """Save the heatmap as an image (PNG by default; the suffix picks the format)."""
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        path = Path(path)
        hm = self.heatmap()
        fig, ax = plt.subplots(figsize=(1.2 + 0.9 * len(self.room_ids), 6.5))
        try:
            im = ax.imshow(
                hm, aspect="auto", cmap="viridis", vmin=0.0, vmax=max(0.01, float(hm.max()))
            )
            ax.set_xticks(range(len(self.room_ids)), self.room_ids, rotation=45, ha="right")
            ax.set_yticks(range(0, HOURS, 2), [f"{h:02d}:00" for h in range(0, HOURS, 2)])
            ax.set_title("P(person in room | hour)")
            fig.colorbar(im, ax=ax)
            fig.tight_layout()
            buf = io.BytesIO()
            fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=100)
        finally:
            plt.close(fig)
        atomic_write_bytes(path, buf.getvalue())

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> RoutineModel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals --------------------------------------------------------------

    def _hour_bin(self, t: float) -> int:
        return int(round(self.hour_of(t))) % HOURS

    def _p_hour(self, hour: float) -> NDArray[np.float64]:
        if not 0.0 <= hour <= 24.0:
            raise ValueError(f"hour: expected 0–24, got {hour}")
        s = self.settings
        # Circular distance from the query hour to each hourly bin centre.
        d = np.abs((np.arange(HOURS) - hour + 12.0) % HOURS - 12.0)
        w = np.exp(-0.5 * (d / s.hour_sigma) ** 2)
        with self._lock:
            learned = w @ self._counts
        alpha = s.prior_strength * self.prior[int(round(hour)) % HOURS] + learned
        p = np.maximum(alpha / alpha.sum(), s.floor)
        return np.asarray(p / p.sum())

    def _checked_factors(self, now: float) -> NDArray[np.float64]:
        s = self.settings
        horizon = now - 10.0 * s.checked_decay_min * 60.0  # beyond this the reduction is gone
        with self._lock:
            rows = self._db.execute(
                "SELECT room, MAX(CASE WHEN seen = 0 THEN t END), "
                "MAX(CASE WHEN seen = 1 THEN t END) FROM observations "
                "WHERE t > ? AND t <= ? GROUP BY room",
                (horizon, now),
            ).fetchall()
        out = np.ones(len(self.room_ids))
        for room, empty_t, seen_t in rows:
            if room not in self.room_ids or empty_t is None:
                continue
            if seen_t is not None and seen_t >= empty_t:
                continue  # seen there after the check: the check is stale
            age_min = (now - float(empty_t)) / 60.0
            keep = 1.0 - (1.0 - s.checked_factor) * math.exp(-age_min / s.checked_decay_min)
            out[self.room_ids.index(room)] = keep
        return out

    def _insert(self, t: float, room: str, seen: bool) -> None:
        if room not in self.room_ids:
            raise ValueError(f"room: {room!r} is not one of {', '.join(self.room_ids)}")
        if not math.isfinite(t):
            raise ValueError(f"t: expected a finite Unix time, got {t}")
        with self._lock, self._db:
            self._db.execute(
                "INSERT INTO observations (t, room, seen) VALUES (?, ?, ?)",
                (float(t), room, int(seen)),
            )

    def _open(self) -> sqlite3.Connection:
        self.db_path.parent.mkdir(parents=True, exist_ok=True)
        try:
            db = sqlite3.connect(self.db_path, check_same_thread=False, timeout=5.0)
        except sqlite3.Error as exc:
            raise RoutineError(f"{self.db_path}: cannot open routine database: {exc}") from exc
        try:
            db.execute("PRAGMA journal_mode=WAL")
            with db:
                db.execute(
                    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)"
                )
                db.execute(
                    "CREATE TABLE IF NOT EXISTS observations ("
                    "t REAL NOT NULL, room TEXT NOT NULL, seen INTEGER NOT NULL)"
                )
                db.execute("CREATE INDEX IF NOT EXISTS observations_t ON observations (t)")
                db.execute(
                    "INSERT OR IGNORE INTO meta (key, value) VALUES ('version', ?)",
                    (str(DB_VERSION),),
                )
            row = db.execute("SELECT value FROM meta WHERE key = 'version'").fetchone()
        except sqlite3.DatabaseError as exc:
            db.close()
            raise RoutineError(
                f"{self.db_path}: not a usable routine database ({exc}); "
                "move it aside to start afresh"
            ) from exc
        if row is None or not str(row[0]).isdigit() or int(row[0]) > DB_VERSION:
            db.close()
            raise RoutineError(
                f"{self.db_path}: routine database version {row[0] if row else None!r} is not "
                f"readable by this program (reads ≤ {DB_VERSION})"
            )
        return db

    def _load_counts(self) -> None:
        with self._lock:
            rows = self._db.execute(
                "SELECT t, room FROM observations WHERE seen = 1 ORDER BY t"
            ).fetchall()
            for t, room in rows:
                if room in self.room_ids:  # rooms since removed from the map are ignored
                    self._count(float(t), room)

    def _count(self, t: float, room: str) -> None:
        """Add one sighting (caller holds the lock), ageing older ones if forgetting."""
        weight = 1.0
        half_life_s = self.settings.half_life_days * 86400.0
        if half_life_s > 0 and math.isfinite(self._latest):
            if t > self._latest:
                self._counts *= 0.5 ** ((t - self._latest) / half_life_s)
            else:
                weight = 0.5 ** ((self._latest - t) / half_life_s)
        self._latest = max(self._latest, t)
        self._counts[self._hour_bin(t), self.room_ids.index(room)] += weight


def _prior_array(
    heatmap: Heatmap | None, room_ids: tuple[str, ...], floor: float
) -> NDArray[np.float64]:
    """(24, rooms) normalised prior; hours missing from a per-hour map copy the nearest one."""
    n = len(room_ids)
    out = np.full((HOURS, n), 1.0 / n)
    if not heatmap:
        return out
    keys = list(heatmap.keys())
    if all(isinstance(k, str) for k in keys):
        rows: dict[int, Mapping[str, Any]] = {h: heatmap for h in range(HOURS)}  # type: ignore[misc]
    elif all(isinstance(k, int) and not isinstance(k, bool) for k in keys):
        rows = {int(k): v for k, v in heatmap.items()}  # type: ignore[misc]
        for h in rows:
            if not 0 <= h < HOURS:
                raise ValueError(f"prior_heatmap[{h}]: hour outside 0–23")
    else:
        raise ValueError("prior_heatmap: expected room → p, or hour (0–23) → {room → p}")
    given = sorted(rows)
    for h in range(HOURS):
        src = min(given, key=lambda g: min(abs(g - h), HOURS - abs(g - h)))
        row = rows[src]
        if not isinstance(row, Mapping):
            raise ValueError(f"prior_heatmap[{src}]: expected a mapping room → p")
        unknown = set(row) - set(room_ids)
        if unknown:
            raise ValueError(
                f"prior_heatmap[{src}]: unknown rooms {', '.join(sorted(map(str, unknown)))}"
            )
        # Noisy heatmaps (the benchmark adds Gaussian noise) may go negative: clip.
        vals = np.array([max(float(row.get(r, 0.0)), 0.0) for r in room_ids]) + floor
        out[h] = vals / vals.sum()
    return out
