"""What a service trusts of an inbound message's time: its stamp and its cycle number.

A message stamped far ahead of or far behind this process's clock, or numbered far from the
cycle the service is at, is refused: a forged or replayed message must neither be executed
nor move the service's idea of "now". ``InboundGate.check(msg)`` returns why a message is
refused (None: accepted); refusals are counted per kind and logged as one WARNING line per kind
every ``warn_every_s`` with the number refused since the last line.

The current cycle is the newest accepted one. A cycle more than ``max_cycle_jump`` away from it
is refused and does not move it, so one forged huge cycle never makes the real ones look
stale (the first cycle seen counts as current only once a second one near it agrees); when
``resync_after`` refused messages in a row count up consistently from each other (the sender
really restarted its numbering), the gate follows them. Used by motion, actuator and reasoner;
the bus's own stamp check (common.bus) runs before, this one also guards the cycle numbers.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable

from pydantic import BaseModel, ConfigDict, Field

log = logging.getLogger(__name__)


class InboundSettings(BaseModel):
    """Trust bounds on inbound message time (seconds, cycles)."""

    model_config = ConfigDict(extra="forbid")
    max_stamp_ahead_s: float = Field(2.0, gt=0)
    max_stamp_age_s: float = Field(30.0, gt=0)
    max_cycle_jump: int = Field(100, ge=1)
    resync_after: int = Field(3, ge=2)
    warn_every_s: float = Field(5.0, ge=0)


class InboundGate:
    """Stamp and cycle checks for one kind of inbound message (thread-safe)."""

    def __init__(
        self,
        what: str,
        settings: InboundSettings | None = None,
        clock_ns: Callable[[], int] = time.time_ns,
        monotonic: Callable[[], float] = time.monotonic,
    ):
        self.what = what
        self.settings = settings or InboundSettings()
        self.clock_ns = clock_ns
        self.monotonic = monotonic
        self.current: int | None = None
        self._confirmed = False  # two accepted cycles near each other agree on the current one
        self.refused: Counter[str] = Counter()
        self._run: list[int] = []  # consecutive refused cycles that follow each other
        self._unreported: Counter[str] = Counter()
        self._last_warning: dict[str, float] = {}
        self._lock = threading.Lock()

    def stamp_problem(self, stamp_ns: int) -> str | None:
        """Why ``stamp_ns`` is not believable now (None: it is)."""
        s = self.settings
        offset_s = (stamp_ns - self.clock_ns()) / 1e9
        if offset_s > s.max_stamp_ahead_s:
            return f"stamped {offset_s:.3g} s ahead of this clock (at most {s.max_stamp_ahead_s:g} s)"
        if -offset_s > s.max_stamp_age_s:
            return f"stamped {-offset_s:.3g} s in the past (at most {s.max_stamp_age_s:g} s)"
        return None

    def check(self, stamp_ns: int, cycle: int | None = None) -> str | None:
        """Refusal reason for a message stamped ``stamp_ns`` for ``cycle`` (None: accepted)."""
        problem = self.stamp_problem(stamp_ns)
        if problem is not None:
            return self._refuse("stamp", problem, cycle)
        if cycle is None:
            return None
        with self._lock:
            problem = self._cycle_problem(cycle)
        return None if problem is None else self._refuse("cycle", problem, cycle)

    def _cycle_problem(self, cycle: int) -> str | None:
        jump = self.settings.max_cycle_jump
        if self.current is None or abs(cycle - self.current) <= jump:
            self._confirmed = self.current is not None
            self.current = cycle if self.current is None else max(self.current, cycle)
            self._run.clear()
            return None
        if not self._confirmed:  # one message alone set the current cycle: the next one may correct it
            self.current = cycle
            return None
        if self._run and 0 < cycle - self._run[-1] <= jump:
            self._run.append(cycle)
        else:
            self._run = [cycle]
        if len(self._run) >= self.settings.resync_after:
            log.warning(
                "%s: cycle numbering restarted at %d (was at %d): following it", self.what, self._run[0], self.current
            )
            self.current = cycle
            self._run.clear()
            return None
        return f"cycle {cycle} is more than {jump} cycles from the current cycle {self.current}"

    def _refuse(self, kind: str, problem: str, cycle: int | None) -> str:
        label = f"cycle {cycle}: " if cycle is not None else ""
        reason = f"{label}{problem}"
        with self._lock:
            self.refused[kind] += 1
            self._unreported[kind] += 1
            now = self.monotonic()
            last = self._last_warning.get(kind)
            if last is not None and now - last < self.settings.warn_every_s:
                return reason
            self._last_warning[kind] = now
            count, self._unreported[kind] = self._unreported[kind], 0
        more = f" ({count} refused for this since the last line)" if count > 1 else ""
        log.warning("%s refused: %s%s", self.what, reason, more)
        return reason
