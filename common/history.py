"""The interaction memory buffer: H_{t-1} = {T_{t-1}^{i,*}, I_{t-1}^{m,*,f}, T_{t-1}^{g,full}, T_{t-k:t-1}^{hist}}.

Plain logic, no Zenoh. Scenes and targets are keyed by cycle, so duplicates replace (or are
ignored when identical), late and out-of-order cycles slot into place, and anything older than
the window of ``k`` cycles behind the newest is dropped. A scene whose cycle lies far behind the
window but whose stamp is newer than everything held means perception restarted its count: the
buffer starts a new epoch (clears itself) instead of dropping the new interaction.

Implausible cycles and stamps are rejected (counted in ``stats.rejected``, one rate-limited
WARNING), never stored: a cycle more than ``max_cycle_jump`` ahead of the newest held (beyond what
the time between the stamps allows at ``min_cycle_s`` per cycle), a cycle more than
``max_cycle_jump`` behind that does not start a new epoch, a stamp more than ``max_ahead_s``
ahead of this machine's clock, or more than ``max_behind_s`` behind the newest stamp held. One
forged message (cycle 2**62) therefore cannot push every later scene out of the window.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from common.messages import GazeTarget, HistoryEntry, InteractionHistory, Message, SceneObservation

log = logging.getLogger(__name__)


@dataclass
class BufferStats:
    scenes: int = 0
    targets: int = 0
    duplicates: int = 0
    late_dropped: int = 0
    epochs: int = 0
    rejected: int = 0


class RateLimitedWarning:
    """A WARNING at most every ``every_s`` seconds; the lines held back are counted in the next."""

    def __init__(self, logger: logging.Logger, every_s: float = 10.0):
        self.logger, self.every_s = logger, every_s
        self._last = -float("inf")
        self._held = 0

    def __call__(self, msg: str, *args: object) -> None:
        now = time.monotonic()
        if now - self._last < self.every_s:
            self._held += 1
            return
        held, self._held, self._last = self._held, 0, now
        self.logger.warning(msg + (" (%d more like it not shown)" if held else ""), *args, *((held,) if held else ()))


class MemoryBuffer:
    """The last ``k`` cycles (plus the newest) of scenes and targets."""

    def __init__(
        self,
        k: int = 10,
        *,
        max_cycle_jump: int = 50,
        min_cycle_s: float = 0.05,
        max_ahead_s: float | None = 10.0,
        max_behind_s: float | None = 3600.0,
        clock_ns: Callable[[], int] = time.time_ns,
    ):
        if k < 0:
            raise ValueError("k must be >= 0")
        self.k = k
        self.max_cycle_jump, self.min_cycle_s = max(max_cycle_jump, k), min_cycle_s
        self.max_ahead_s, self.max_behind_s = max_ahead_s, max_behind_s
        self.clock_ns = clock_ns
        self._scenes: dict[int, SceneObservation] = {}
        self._targets: dict[int, GazeTarget] = {}
        self.stats = BufferStats()
        self._warn = RateLimitedWarning(log)

    # ------------------------------------------------------------------ updates
    @property
    def newest(self) -> int | None:
        cycles = list(self._scenes) + list(self._targets)
        return max(cycles) if cycles else None

    def _newest_stamp(self) -> int:
        stamps = [m.stamp_ns for m in (*self._scenes.values(), *self._targets.values())]
        return max(stamps, default=0)

    def implausible(self, cycle: int, stamp_ns: int, what: str) -> str | None:
        """Why a message of ``cycle`` and ``stamp_ns`` cannot be genuine here (None: plausible)."""
        if self.max_ahead_s is not None and stamp_ns > self.clock_ns() + self.max_ahead_s * 1e9:
            return f"stamp {(stamp_ns - self.clock_ns()) / 1e9:.0f} s ahead of this clock"
        newest = self.newest
        if newest is None:
            return None
        newest_stamp = self._newest_stamp()
        if self.max_behind_s is not None and stamp_ns < newest_stamp - self.max_behind_s * 1e9:
            return f"stamp {(newest_stamp - stamp_ns) / 1e9:.0f} s behind the newest held"
        if cycle > newest + self.max_cycle_jump:
            allowed = self.max_cycle_jump + max(0, stamp_ns - newest_stamp) / 1e9 / self.min_cycle_s
            if cycle - newest > allowed:
                return f"cycle {cycle} is {cycle - newest} ahead of the newest held ({newest})"
        if cycle < newest - self.max_cycle_jump and not (what == "scene" and stamp_ns > newest_stamp):
            return f"cycle {cycle} is {newest - cycle} behind the newest held ({newest})"
        return None

    def _admit(self, cycle: int, stamp_ns: int, what: str) -> bool:
        why = self.implausible(cycle, stamp_ns, what)
        if why is not None:
            self.stats.rejected += 1
            self._warn("rejected a %s: %s (%d rejected so far)", what, why, self.stats.rejected)
            return False
        newest = self.newest
        if newest is None or cycle >= newest - self.k:
            return True
        if what == "scene" and stamp_ns > self._newest_stamp():
            log.info("scene cycle %d after %d with a newer stamp: perception restarted, new epoch", cycle, newest)
            self.clear()
            self.stats.epochs += 1
            return True
        self.stats.late_dropped += 1
        log.debug("dropped a late %s of cycle %d (window starts at %d)", what, cycle, newest - self.k)
        return False

    def add_scene(self, scene: SceneObservation) -> bool:
        """Store a scene; False when it was a duplicate or too late for the window."""
        old = self._scenes.get(scene.cycle)
        if old is not None and old.stamp_ns == scene.stamp_ns:
            self.stats.duplicates += 1
            return False
        if not self._admit(scene.cycle, scene.stamp_ns, "scene"):
            return False
        self._scenes[scene.cycle] = scene
        self.stats.scenes += 1
        self._trim()
        return True

    def add_target(self, target: GazeTarget) -> bool:
        """Store the target chosen for a cycle; False when duplicate or too late."""
        old = self._targets.get(target.cycle)
        if old is not None and old.stamp_ns == target.stamp_ns:
            self.stats.duplicates += 1
            return False
        if not self._admit(target.cycle, target.stamp_ns, "target"):
            return False
        self._targets[target.cycle] = target
        self.stats.targets += 1
        self._trim()
        return True

    def add(self, message: Message) -> bool:
        if isinstance(message, SceneObservation):
            return self.add_scene(message)
        if isinstance(message, GazeTarget):
            return self.add_target(message)
        raise TypeError(f"memory holds scenes and targets, not {type(message).__name__}")

    def clear(self) -> None:
        self._scenes.clear()
        self._targets.clear()

    def _trim(self) -> None:
        newest = self.newest
        if newest is None:
            return
        floor = newest - self.k
        for store in (self._scenes, self._targets):
            for cycle in [c for c in store if c < floor]:
                del store[cycle]

    # ------------------------------------------------------------------ queries
    def history(self, before: int | None = None, images: bool = False) -> InteractionHistory:
        """H_{t-1} for t = ``before`` (default: after the newest cycle held).

        ``previous_scene``/``previous_target`` are the newest cycle below ``before``; ``entries``
        the last ``k`` cycles below ``before``, oldest first. Images only with ``images``.
        """
        limit = before if before is not None else (self.newest + 1 if self.newest is not None else 0)
        cycles = sorted(c for c in set(self._scenes) | set(self._targets) if c < limit)[-self.k :] if self.k else []
        last = max((c for c in set(self._scenes) | set(self._targets) if c < limit), default=None)
        scene = self._scenes.get(last) if last is not None else None
        if scene is not None and not images and scene.image is not None:
            scene = scene.model_copy(update={"image": None})
        return InteractionHistory(
            k=self.k,
            last_cycle=last,
            previous_scene=scene,
            previous_target=self._targets.get(last) if last is not None else None,
            entries=[self._entry(c) for c in cycles],
        )

    def _entry(self, cycle: int) -> HistoryEntry:
        scene, target = self._scenes.get(cycle), self._targets.get(cycle)
        entry = HistoryEntry(cycle=cycle)
        if scene is not None:
            entry.stamp_ns, entry.description, entry.transcript = scene.stamp_ns, scene.description, scene.transcript
            entry.events = list(scene.events)
        if target is not None:
            entry.target_mark, entry.target_track = target.mark, target.track_id
            entry.target_label, entry.target_regularity = target.label, target.regularity
            entry.stamp_ns = entry.stamp_ns or target.stamp_ns
        return entry

    def records(self) -> Iterator[Message]:
        """Every held message in cycle order (scene before target), for compaction."""
        for cycle in sorted(set(self._scenes) | set(self._targets)):
            if cycle in self._scenes:
                yield self._scenes[cycle]
            if cycle in self._targets:
                yield self._targets[cycle]
