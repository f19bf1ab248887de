"""Which input stamps perception takes: no single message may move its clock.

Perception's sensor time comes from the stamps themselves (``node.SensorClock``), so a frame
stamped a day ahead, or a backlog of old frames delivered after a stall, would otherwise
move the windows. Each colour frame, depth frame and audio chunk is checked against sensor
time as it was before the message came:

- **ahead**: stamped more than ``ahead_s`` past sensor time — rejected;
- **behind**: stamped more than ``behind_s`` before sensor time (a stale backlog, a stamp far
  in the past) — rejected; audio may lag a little more (``audio_behind_s``).

Rejections are counted per stream and reason, and logged at most once per stream and reason
every ``warn_every_s`` with the count. When every colour frame has been rejected for
``reanchor_s`` (local time), it is the clock that is wrong (the first frame was the odd one,
or the sensor's clock jumped): ``StampGuard.check`` answers ``"reanchor"`` and the caller
starts its clock again from the frames now arriving.
"""

from __future__ import annotations

import logging
from typing import Literal

from common.bus import RateLimitedLog

log = logging.getLogger(__name__)
S = 1_000_000_000
Verdict = Literal["ahead", "behind", "reanchor"] | None


class StampGuard:
    def __init__(
        self,
        ahead_s: float = 2.0,
        behind_s: float = 3.0,
        audio_behind_s: float = 10.0,
        reanchor_s: float = 3.0,
        warn_every_s: float = 5.0,
    ):
        self.ahead_ns, self.behind_ns, self.audio_behind_ns = (
            int(ahead_s * S),
            int(behind_s * S),
            int(audio_behind_s * S),
        )
        self.reanchor_ns = int(reanchor_s * S)
        self.rejected: dict[str, int] = {}  # "<stream>_<reason>" -> count
        self._warn = RateLimitedLog(log, warn_every_s)
        self._rejecting_since: int | None = None  # local ns of the first colour frame of a run of rejections

    def check(self, stream: str, stamp_ns: int, sensor_now_ns: int | None, local_ns: int) -> Verdict:
        """None: take the message; "ahead"/"behind": drop it (counted, logged); "reanchor" (colour
        only): colour frames have all been rejected for ``reanchor_s``, restart the clock on this one."""
        if sensor_now_ns is None:
            return None
        skew = stamp_ns - sensor_now_ns
        behind = self.audio_behind_ns if stream == "audio" else self.behind_ns
        why: Verdict = "ahead" if skew > self.ahead_ns else "behind" if skew < -behind else None
        if stream == "color":
            if why is None:
                self._rejecting_since = None
            elif self._rejecting_since is None:
                self._rejecting_since = local_ns
            elif local_ns - self._rejecting_since >= self.reanchor_ns:
                self._rejecting_since = None
                log.warning(
                    "every colour frame for %.1f s was stamped %.1f s off perception's clock: clock restarted on them",
                    self.reanchor_ns / S,
                    skew / S,
                )
                return "reanchor"
        if why is not None:
            name = f"{stream}_{why}"
            self.rejected[name] = self.rejected.get(name, 0) + 1
            self._warn.warning(
                stream,
                why,
                "%s stamped %.3f s %s perception's clock: dropped (%d so far)",
                stream,
                abs(skew) / S,
                "ahead of" if why == "ahead" else "behind",
                self.rejected[name],
            )
        return why
