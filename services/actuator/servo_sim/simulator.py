"""The servo simulator: servos of one protocol answering on a pty, served by a background thread."""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from common.errors import ConfigError
from services.actuator.servo_sim.faults import FAULTS, FaultPlan
from services.actuator.servo_sim.framing import framing_for
from services.actuator.servo_sim.instructions import Instructions
from services.actuator.servo_sim.pty_port import PtyPort
from services.actuator.servo_sim.servo import DEFAULT_MODELS, ServoParams, SimServo
from services.actuator.tables import TABLES

log = logging.getLogger(__name__)


class ServoSimulator:
    """Simulated servos of one protocol on a pty, served by a background thread.

    Use as a context manager or call ``start()``/``stop()``. ``link`` (optional) is a symlink
    kept pointing at the current pty, like a udev ``/dev/serial/by-id`` name.
    """

    def __init__(
        self,
        protocol: str,
        ids: Iterable[int] = (1, 2, 3, 4, 5),
        clock: Callable[[], float] = time.monotonic,
        faults: FaultPlan | None = None,
        params: ServoParams | None = None,
        model_number: int | None = None,
        link: str | os.PathLike | None = None,
    ):
        if protocol not in TABLES:
            raise ConfigError(f"unknown servo protocol {protocol!r}; known: {sorted(TABLES)}")
        self.protocol = protocol
        self._framing = framing_for(protocol)
        model = model_number or DEFAULT_MODELS[protocol]
        self.servos: dict[int, SimServo] = {
            i: SimServo(i, protocol, model, params or ServoParams()) for i in sorted(set(ids))
        }
        self.vanished: set[int] = set()
        self._instructions = Instructions(protocol, self._framing, self.servos, self.vanished)
        self.faults = faults or FaultPlan()
        self.clock = clock
        self._pty = PtyPort(link)
        self.requests = 0  # packets answered (or deliberately ignored) so far
        self._served = threading.Condition()
        self._last_t = clock()
        self._lock = threading.RLock()
        self._buf = bytearray()
        self._thread: threading.Thread | None = None
        self._running = False

    # ----------------------------------------------------------------- lifetime
    def start(self) -> ServoSimulator:
        self._pty.open()
        self._running = True
        self._thread = threading.Thread(target=self._serve, name=f"servo-sim-{self.protocol}", daemon=True)
        self._thread.start()
        log.info("%s servo simulator with ids %s on %s", self.protocol, sorted(self.servos), self.path)
        return self

    def stop(self) -> None:
        """Stop serving and close the pty (an open client then sees an I/O error)."""
        if not self._running:
            return
        self._running = False
        self._pty.wake()
        if self._thread:
            self._thread.join(timeout=2.0)
        self._pty.close()

    def __enter__(self) -> ServoSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def path(self) -> str:
        """The pty device ("" until started)."""
        return self._pty.path

    @property
    def link(self) -> Path | None:
        return self._pty.link

    @property
    def port(self) -> str:
        """What a client should open: the link if there is one, else the pty path."""
        return str(self.link) if self.link else self.path

    # ----------------------------------------------------------------- faults and inspection
    def inject(self, kind: str, ids: int | Iterable[int] | None = None, count: int | None = 1) -> None:
        """Spoil the next ``count`` replies (None: all, until cleared) of ``ids`` (None: every id)."""
        if kind not in FAULTS:
            raise ConfigError(f"unknown fault {kind!r}; known: {FAULTS}")
        targets = self._ids(ids)
        with self._lock:
            if kind == "vanish":
                self.vanished.update(targets)
                return
            for servo_id in targets:
                self.faults.counted.setdefault(servo_id, {})[kind] = count

    def restore(self, ids: int | Iterable[int] | None = None) -> None:
        """Bring vanished servos back and clear their counted faults."""
        with self._lock:
            for servo_id in self._ids(ids):
                self.vanished.discard(servo_id)
                self.faults.counted.pop(servo_id, None)

    def set_alarm(self, servo_id: int, bits: int) -> None:
        """Raise hardware alarm bits (STS status byte; Dynamixel Hardware_Error_Status)."""
        with self._lock:
            self.servos[servo_id].alarm_bits = bits

    def _ids(self, ids: int | Iterable[int] | None) -> list[int]:
        if ids is None:
            return list(self.servos)
        return [ids] if isinstance(ids, int) else list(ids)

    def snapshot(self, servo_id: int) -> dict[str, float | bool]:
        """Present position (ticks), goal, torque of one servo, advanced to ``clock()``."""
        with self._lock:
            self._advance()
            s = self.servos[servo_id]
            return {
                "position": s.position,
                "goal": s.get("Goal_Position"),
                "torque": s.torque_on,
                "velocity": s.velocity,
            }

    def _advance(self) -> None:
        now = self.clock()
        dt, self._last_t = now - self._last_t, now
        for servo in self.servos.values():
            servo.advance(dt)

    # ----------------------------------------------------------------- serving
    def _serve(self) -> None:
        while self._running:
            try:
                if not self._pty.wait_readable() or not self._running:
                    return
                chunk = self._pty.read()
            except OSError:
                return
            self._buf += chunk
            try:
                self._drain()
            except Exception:  # the simulator must keep answering
                log.exception("servo simulator failed on %s", bytes(self._buf).hex(" "))
                self._buf.clear()

    def _drain(self) -> None:
        while True:
            frame = self._framing.next_frame(self._buf)
            if frame is None:
                return
            parsed = self._framing.parse(frame)
            if parsed is None:
                continue
            with self._lock:
                self._advance()
                replies = self._instructions.handle(*parsed)
            self._emit(replies)
            with self._served:
                self.requests += 1
                self._served.notify_all()

    def wait_requests(self, count: int, timeout_s: float = 2.0) -> bool:
        """Block until ``count`` packets have been handled in total (their replies sent)."""
        with self._served:
            return self._served.wait_for(lambda: self.requests >= count, timeout_s)

    def _emit(self, replies: list[tuple[int, bytes]]) -> None:
        out = bytearray()
        for servo_id, packet in replies:
            if self.faults.take(servo_id, "drop"):
                continue
            if self.faults.take(servo_id, "corrupt"):
                packet = packet[:-1] + bytes((packet[-1] ^ 0x5A,))
            if self.faults.take(servo_id, "late"):
                self._pty.write(bytes(out))
                out.clear()
                time.sleep(self.faults.late_s)
            out += packet
        self._pty.write(bytes(out))
