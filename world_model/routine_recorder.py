"""What the running robot learns of the person's routine, kept in the routine database.

- A verification that saw the person (a fall confirmed, or a VLM answer that
  mentions a person) is a *sighting* in the room the camera looked into
  (``skill/verify/result``).
- A room the robot checked and found nothing in is *checked empty*
  (the world model's ``room_checked`` observations).

The heatmap the world model uses comes from the database once it holds
``min_sightings`` sightings; until then the given heatmap stands. Observations
older than ``retention_days`` are deleted at start and every hour
(``home-emergency forget`` deletes them on demand).
"""

from __future__ import annotations

import logging
import re
import threading
import time

import zenoh

from interfaces.keys import Keys
from interfaces.messages import (
    VERIFY,
    EmergencyClass,
    Observation,
    SkillResult,
    VerifyOutcome,
    VerifyResult,
    decode,
    result_type,
)
from interfaces.session import DropCounter, payload_bytes, safe_handler, undeclare
from world_model.routine import RoutineModel

log = logging.getLogger(__name__)

_PERSON = re.compile(r"\b(person|people|man|woman|someone|somebody|child|human)\b", re.I)


def saw_person(data: VerifyResult) -> bool:
    """Whether a verify result says a person is in view."""
    if data.outcome == VerifyOutcome.EMERGENCY and data.emergency_class == EmergencyClass.FALL:
        return True
    return bool(_PERSON.search(data.reasoning))


class RoutineRecorder:
    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        routine: RoutineModel,
    ) -> None:
        self.routine = routine
        self.settings = routine.settings
        self.dropped = DropCounter()
        self.recorded = 0
        self._stop = threading.Event()
        self._sub = session.declare_subscriber(
            keys.skill_result("verify"),
            safe_handler(
                lambda s: decode(result_type(VERIFY.result), payload_bytes(s)),
                self._on_verify,
                "routine recorder",
                self.dropped,
            ),
        )
        self.apply_retention()
        self._thread = threading.Thread(target=self._retention_loop, daemon=True)
        self._thread.start()

    def _on_verify(self, result: SkillResult[VerifyResult]) -> None:
        if result.data is None:
            return
        room = result.data.view_room
        if room is None or room not in self.routine.room_ids:
            return
        if saw_person(result.data):
            self.routine.record_sighting(time.time(), room)
            self.recorded += 1

    def on_observation(self, obs: Observation) -> None:
        """World-model observations: a room checked and found empty."""
        if obs.kind == "room_checked":
            self.routine.record_checked_empty(obs.t or time.time(), obs.room)
            self.recorded += 1
        elif obs.kind == "person_seen":
            self.routine.record_sighting(obs.t or time.time(), obs.room)
            self.recorded += 1

    def prior(self) -> dict[str, float] | None:
        """The learned P(Ag | r) now, or None while there are too few sightings."""
        if self.routine.sightings() < self.settings.min_sightings:
            return None
        now = time.time()
        return self.routine.p_agent(self.routine.hour_of(now), now)

    def apply_retention(self) -> int:
        days = self.settings.retention_days
        if days <= 0:
            return 0
        n = self.routine.forget(before=time.time() - days * 86400.0)
        if n:
            log.info("routine: %d observations older than %g days deleted", n, days)
        return n

    def _retention_loop(self) -> None:
        while not self._stop.wait(3600.0):
            try:
                self.apply_retention()
            except Exception as exc:  # a locked database now is retried in an hour
                log.warning("routine: retention failed: %s", exc)

    def close(self) -> None:
        self._stop.set()
        undeclare(self._sub)
        self.routine.close()
