"""Zenoh sessions for RGS services: config, typed publishers and subscribers, liveliness.

A service does::

    with open_node(bus_config, "motion") as node:
        pub = node.publisher("shift", GazeShift)
        node.subscribe("target", GazeTarget, on_target)
        node.wait_until_stopped()        # SIGINT/SIGTERM

Callbacks run on Zenoh threads; a payload that fails to decode is logged with its key and
dropped, and an exception in a callback is logged — neither escapes into Zenoh. A message
whose ``stamp_ns`` is too far ahead of this process's clock, or a command stamped too long
ago, is dropped too (``StampLimits``; warnings at most one line per key every few seconds).

Every node counts what it receives, publishes and drops per topic (``Health``) and puts a
``Heartbeat`` every ``bus.heartbeat_s`` from its own thread; ``service_health`` (``rgs
status``) reads them into alive / stalled / gone.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, Literal, TypeVar

import zenoh

from common.codec import decode, encode, encoding_of
from common.config import BusConfig
from common.errors import ConfigError, DecodeError
from common.keys import Keys
from common.messages import Heartbeat, Message, TopicHealth

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)

# Decisions and commands must not be dropped at the sender; sensor streams may be.
COMMAND_TOPICS = frozenset({"scene", "target", "shift", "estop"})
SENSOR_TOPICS = frozenset({"color", "depth", "audio"})
# Topics whose senders stamp each message when they send it and where an old message would
# move the servos (or the state a shift starts from): dropped once older than bus.stamp_age_s.
# Everything else is checked for the future only: sensor streams and scenes may carry a
# recording's or a simulated suite's time, and the memory keeps old targets as history. A
# subscriber that acts on a decision asks for the age check itself (StampLimits.command).
STAMP_AGE_TOPICS = frozenset({"shift", "estop", "joint_state"})
DATA_PRIORITIES = ("data_high", "data", "data_low")  # those of every non-command topic (_qos)
WARN_EVERY_S = 5.0  # at most one warning line per key and cause in this time (with the count)
HEARTBEAT_MISSING_S = 3.0  # a live token without a heartbeat for this long is a stalled service


def _insert(cfg: zenoh.Config, path: str, value: Any) -> None:
    try:
        cfg.insert_json5(path, json.dumps(value))
    except Exception as exc:  # zenoh raises ZError with the offending path
        raise ConfigError(f"zenoh config '{path}' = {value!r}: {exc}") from None


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """Translate a BusConfig into a zenoh.Config (an extra JSON5 file is applied first)."""
    if bus.zenoh_config:
        if not Path(bus.zenoh_config).exists():
            raise ConfigError(f"zenoh config file {bus.zenoh_config} does not exist")
        cfg = zenoh.Config.from_file(bus.zenoh_config)
    else:
        cfg = zenoh.Config()
    _insert(cfg, "mode", bus.mode)
    if bus.mode == "client" and not bus.connect:
        raise ConfigError("bus.connect: a client needs at least one endpoint to connect to")
    if bus.connect:
        _insert(cfg, "connect/endpoints", bus.connect)
    if bus.listen:
        _insert(cfg, "listen/endpoints", bus.listen)
    _insert(cfg, "scouting/multicast/enabled", bus.multicast_scouting)
    _insert(cfg, "scouting/delay", 0)
    _insert(cfg, "transport/shared_memory/enabled", bus.shared_memory)
    init_ms, max_ms = bus.retry_ms
    _insert(cfg, "connect/retry", {"period_init_ms": init_ms, "period_max_ms": max_ms, "period_increase_factor": 1.5})
    _insert(cfg, "transport/link/tx/lease", bus.lease_ms)
    for priority in DATA_PRIORITIES:
        _insert(cfg, f"transport/link/tx/queue/size/{priority}", bus.tx_queue_batches)
    _apply_security(cfg, bus)
    return cfg


def read_password(bus: BusConfig) -> str:
    """The password of ``bus.user``, from ``bus.password_file`` (ConfigError naming the field)."""
    if not bus.password_file:
        raise ConfigError("bus.password_file: required when bus.user is set")
    try:
        return Path(bus.password_file).read_text().strip()
    except OSError as exc:
        raise ConfigError(f"bus.password_file: cannot read {bus.password_file}: {exc}") from None


def _tls(endpoints: list[str]) -> bool:
    return any(ep.startswith("tls/") for ep in endpoints)


def _apply_security(cfg: zenoh.Config, bus: BusConfig) -> None:
    if bus.tls:
        tls: dict[str, Any] = {"root_ca_certificate": bus.tls.root_ca_certificate, "enable_mtls": bus.tls.enable_mtls}
        if bus.tls.certificate and bus.tls.private_key:
            # the certificate goes with the side that speaks TLS: a router listening on tls/, a
            # session dialling tls/ (a PC's router joining the board's, a client)
            sides = [side for side, eps in (("listen", bus.listen), ("connect", bus.connect)) if _tls(eps)]
            for side in sides or ["listen" if bus.mode == "router" else "connect"]:
                tls[f"{side}_certificate"] = bus.tls.certificate
                tls[f"{side}_private_key"] = bus.tls.private_key
        _insert(cfg, "transport/link/tls", tls)
    if bus.user:
        _insert(cfg, "transport/auth/usrpwd/user", bus.user)
        _insert(cfg, "transport/auth/usrpwd/password", read_password(bus))
    if bus.credentials_file:
        _insert(cfg, "transport/auth/usrpwd/dictionary_file", bus.credentials_file)


def open_session(bus: BusConfig) -> zenoh.Session:
    """Open a Zenoh session; a client that cannot reach its router raises ConfigError."""
    cfg = zenoh_config(bus)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise ConfigError(f"cannot open a Zenoh {bus.mode} session (connect={bus.connect}): {exc}") from None


def _qos(topic: str) -> dict[str, Any]:
    if topic in COMMAND_TOPICS:
        return {"congestion_control": zenoh.CongestionControl.BLOCK, "priority": zenoh.Priority.INTERACTIVE_HIGH}
    if topic == "audio":  # small, and speech needs every chunk: not queued behind frames
        return {"congestion_control": zenoh.CongestionControl.DROP, "priority": zenoh.Priority.DATA_HIGH}
    if topic in SENSOR_TOPICS:
        return {"congestion_control": zenoh.CongestionControl.DROP, "priority": zenoh.Priority.DATA_LOW}
    return {"congestion_control": zenoh.CongestionControl.DROP, "priority": zenoh.Priority.DATA}


def _matching(status: object) -> bool:
    """Whether a matching status says "matched" (zenoh's stubs call it a bool; it is a MatchingStatus)."""
    return bool(getattr(status, "matching", status))


def _set_when_matching(event: threading.Event) -> Callable[[object], None]:
    """A matching-listener callback that sets ``event`` once something matches."""

    def on_status(status: object) -> None:
        if _matching(status):
            event.set()

    return on_status


class Publisher(Generic[M]):
    """A typed publisher: ``put`` takes a message of its type and encodes it."""

    def __init__(
        self, zpub: zenoh.Publisher, message_type: type[M], health: Health | None = None, topic: str | None = None
    ):
        self._pub = zpub
        self.message_type = message_type
        self.key = str(zpub.key_expr)
        self._health = health
        self._topic = topic or self.key

    def put(self, message: M) -> None:
        if not isinstance(message, self.message_type):
            raise TypeError(f"{self.key} publishes {self.message_type.__name__}, not {type(message).__name__}")
        self._pub.put(encode(message))
        if self._health is not None:
            self._health.sent(self._topic)

    def has_subscribers(self) -> bool:
        return _matching(self._pub.matching_status)

    def wait_for_subscribers(self, timeout_s: float = 5.0) -> bool:
        """Block until at least one subscriber matches (event-driven), or the timeout."""
        matched = threading.Event()
        listener = self._pub.declare_matching_listener(_set_when_matching(matched))
        try:
            if _matching(self._pub.matching_status):
                return True
            return matched.wait(timeout_s)
        finally:
            listener.undeclare()

    def undeclare(self) -> None:
        self._pub.undeclare()


@dataclass(frozen=True)
class StampLimits:
    """How far a message's ``stamp_ns`` may be from the receiver's clock; 0 turns a check off.

    ``ahead_s``: a message stamped further in the future is dropped (a sender whose clock is
    wrong, or a forged stamp, would otherwise move windows and orderings a long way ahead).
    ``age_s``: a message stamped longer ago is dropped (a replayed or long-delayed command).
    """

    ahead_s: float = 0.0
    age_s: float = 0.0

    @classmethod
    def for_topic(cls, bus: BusConfig, topic: str) -> StampLimits:
        """The defaults of a topic: the future check everywhere, the age check on STAMP_AGE_TOPICS."""
        return cls(bus.stamp_ahead_s, bus.stamp_age_s if topic in STAMP_AGE_TOPICS else 0.0)

    @classmethod
    def command(cls, bus: BusConfig) -> StampLimits:
        """Both checks: for a subscriber that acts on what it gets (motion on targets)."""
        return cls(bus.stamp_ahead_s, bus.stamp_age_s)

    @classmethod
    def off(cls) -> StampLimits:
        """Trust the stamps (a replay of a recording at its own time, a simulated suite)."""
        return cls()

    def verdict(self, stamp_ns: int, now_ns: int) -> Literal["future", "stale"] | None:
        skew = stamp_ns - now_ns
        if self.ahead_s and skew > self.ahead_s * 1e9:
            return "future"
        if self.age_s and -skew > self.age_s * 1e9:
            return "stale"
        return None


class RateLimitedLog:
    """Warnings of one kind at most once per key every ``every_s``, each with the count since the last."""

    def __init__(self, logger: logging.Logger, every_s: float = WARN_EVERY_S):
        self._log = logger
        self._every_ns = int(every_s * 1e9)
        self._lock = threading.Lock()
        self._state: dict[tuple[str, str], tuple[int, int]] = {}  # (key, cause) -> (last line, suppressed)

    def warning(self, key: str, cause: str, fmt: str, *args: Any) -> bool:
        """Log ``fmt % args`` (with the count of the suppressed ones) unless logged lately; True if logged."""
        now = time.monotonic_ns()
        with self._lock:
            last, suppressed = self._state.get((key, cause), (None, 0))
            if last is not None and now - last < self._every_ns:
                self._state[(key, cause)] = (last, suppressed + 1)
                return False
            self._state[(key, cause)] = (now, 0)
        more = f" ({suppressed} more like it since the last line)" if suppressed else ""
        self._log.warning(fmt + "%s", *args, more)
        return True


_stamp_warnings = RateLimitedLog(log)


def safe_callback(
    key_hint: str,
    expected: type[M] | None,
    handler: Callable[[M, str], None],
    health: Health | None = None,
    stamps: StampLimits | None = None,
    exact_key: str | None = None,
) -> Callable[[zenoh.Sample], None]:
    """Wrap ``handler(message, key)`` for Zenoh: decode, validate, check the stamp, count, and never raise.

    ``key_hint`` names the topic in counts and logs; ``stamps`` None checks no stamp; with
    ``exact_key``, a sample put on any other key expression (a wildcard put that covers it) is dropped."""

    def callback(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if exact_key is not None and key != exact_key:
            _stamp_warnings.warning(key, "wildcard", "dropped a command put on %s, not on %s", key, exact_key)
            if health is not None:
                health.dropped(key_hint, "bad")
            return
        try:
            message = decode(sample.payload.to_bytes(), expected, key)
        except DecodeError as exc:
            log.warning("dropped a bad message: %s", exc)
            if health is not None:
                health.dropped(key_hint, "bad")
            return
        if stamps is not None:
            now = time.time_ns()
            why = stamps.verdict(message.stamp_ns, now)
            if why is not None:
                _warn_stamp(key, why, message.stamp_ns - now, stamps)
                if health is not None:
                    health.dropped(key_hint, why)
                return
        if health is None:
            _run(handler, message, key, key_hint)
            return
        token = health.enter(key_hint)
        try:
            _run(handler, message, key, key_hint, health)
        finally:
            health.leave(token)

    return callback


def _run(handler: Callable[[M, str], None], message: M, key: str, key_hint: str, health: Health | None = None) -> None:
    try:
        handler(message, key)
    except Exception:  # a service never dies from a callback
        log.exception("handler for %s failed (message dropped)", key_hint)
        if health is not None:
            health.dropped(key_hint, "failed")


def _warn_stamp(key: str, why: str, skew_ns: int, limits: StampLimits) -> None:
    if why == "future":
        ahead = "dropped a message on %s stamped %.3f s ahead of this clock (limit %g s)"
        _stamp_warnings.warning(key, why, ahead, key, skew_ns / 1e9, limits.ahead_s)
    else:
        _stamp_warnings.warning(
            key, why, "dropped a message on %s stamped %.3f s ago (limit %g s)", key, -skew_ns / 1e9, limits.age_s
        )


# --------------------------------------------------------------------------- health


class _LastWarning(logging.Handler):
    """The newest WARNING-or-worse line this process logged, and when (read by every heartbeat)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.line = ""
        self.stamp_ns: int | None = None

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage().splitlines()
            self.line = f"{record.levelname} {record.name}: {text[0] if text else ''}"[:1000]
            self.stamp_ns = int(record.created * 1e9)
        except Exception:  # a log handler never raises
            pass


_last_warning = _LastWarning()
_last_warning_installed = threading.Lock()


def _install_last_warning() -> None:
    with _last_warning_installed:
        root = logging.getLogger()
        if _last_warning not in root.handlers:
            root.addHandler(_last_warning)


@dataclass
class _Topic:
    received: int = 0
    published: int = 0
    bad: int = 0
    stale: int = 0
    future: int = 0
    failed: int = 0
    last_in: int | None = None  # monotonic ns
    last_out: int | None = None


@dataclass(frozen=True)
class OutputExpectation:
    """``output`` must be published at least every ``within_s`` while ``inputs`` keep arriving
    (None: any subscribed topic; empty: always, for a service that publishes on its own clock)."""

    output: str
    within_s: float
    inputs: tuple[str, ...] | None = None


@dataclass
class Health:
    """What one node did, counted on the bus threads; ``beat`` turns it into a Heartbeat.

    The node counts by itself: messages received and dropped in ``safe_callback``, put by
    ``Publisher.put``, replies of its queryables. A service adds what only it knows:
    ``note(name)`` for a counter of its own, ``sent(topic)`` for a message it put some other
    way, ``expect_output(...)`` for the output it owes while its inputs arrive.
    """

    service: str
    handler_stall_s: float = 5.0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)
    _topics: dict[str, _Topic] = field(default_factory=dict, repr=False)
    _notes: dict[str, int] = field(default_factory=dict, repr=False)
    _busy: dict[int, tuple[str, int]] = field(default_factory=dict, repr=False)
    _expect: list[OutputExpectation] = field(default_factory=list, repr=False)
    _ids: Iterator[int] = field(default_factory=itertools.count, repr=False)
    _subscribed: set[str] = field(default_factory=set, repr=False)
    started_mono: int = field(default_factory=time.monotonic_ns)
    started_wall: int = field(default_factory=time.time_ns)

    def _topic(self, topic: str) -> _Topic:
        stats = self._topics.get(topic)
        if stats is None:
            stats = self._topics[topic] = _Topic()
        return stats

    # ------------------------------------------------------------------ counting (any thread)
    def subscribed(self, topic: str) -> None:
        with self._lock:
            self._subscribed.add(topic)
            self._topic(topic)

    def enter(self, topic: str) -> int:
        """A message on ``topic`` goes to its handler now; returns the token ``leave`` takes."""
        now = time.monotonic_ns()
        with self._lock:
            token = next(self._ids)
            stats = self._topic(topic)
            stats.received += 1
            stats.last_in = now
            self._busy[token] = (topic, now)
        return token

    def leave(self, token: int) -> None:
        with self._lock:
            self._busy.pop(token, None)

    def sent(self, topic: str, n: int = 1) -> None:
        """``n`` messages put on ``topic`` (Publisher.put and queryable replies count by themselves)."""
        now = time.monotonic_ns()
        with self._lock:
            stats = self._topic(topic)
            stats.published += n
            stats.last_out = now

    def dropped(self, topic: str, why: Literal["bad", "stale", "future", "failed"]) -> None:
        with self._lock:
            stats = self._topic(topic)
            setattr(stats, why, getattr(stats, why) + 1)

    def note(self, name: str, n: int = 1) -> None:
        """Add ``n`` to the service's own counter ``name`` (shown under ``notes``)."""
        with self._lock:
            self._notes[name] = self._notes.get(name, 0) + n

    def expect_output(self, output: str, within_s: float, inputs: Sequence[str] | None = None) -> None:
        """Call the service stalled when ``output`` has not been published for ``within_s`` while
        ``inputs`` (None: any subscribed topic) arrived in that time; ``inputs=()``: whatever comes in."""
        if within_s <= 0:
            raise ValueError("within_s must be positive")
        with self._lock:
            self._expect.append(OutputExpectation(output, within_s, None if inputs is None else tuple(inputs)))

    # ------------------------------------------------------------------ reading
    def _wall(self, mono: int | None) -> int | None:
        return None if mono is None else self.started_wall + (mono - self.started_mono)

    def stalls(self, now: int | None = None) -> list[str]:
        """The reasons this node is stalled now (empty: making progress)."""
        now = time.monotonic_ns() if now is None else now
        out = []
        with self._lock:
            for topic, since in sorted(self._busy.values(), key=lambda b: b[1]):
                busy_s = (now - since) / 1e9
                if busy_s > self.handler_stall_s:
                    out.append(f"handler for {topic} busy for {busy_s:.1f} s")
                    break
            for e in self._expect:
                inputs = sorted(self._subscribed) if e.inputs is None else list(e.inputs)
                window = int(e.within_s * 1e9)
                if inputs:
                    ins = [s.last_in for t in inputs if (s := self._topics.get(t)) and s.last_in is not None]
                    if not ins or now - max(ins) > window:
                        continue  # idle: no input lately, so no output owed
                stats = self._topics.get(e.output)
                last_out = stats.last_out if stats and stats.last_out is not None else self.started_mono
                if now - last_out > window:
                    what = f" while {', '.join(inputs)} arrive" if inputs else ""
                    out.append(
                        f"no {e.output} for {(now - last_out) / 1e9:.1f} s{what} (expected within {e.within_s:g} s)"
                    )
        return out

    def beat(self, period_s: float) -> Heartbeat:
        """The Heartbeat of this moment."""
        now = time.monotonic_ns()
        stalled = self.stalls(now)
        with self._lock:
            topics = {
                name: TopicHealth(
                    received=t.received,
                    published=t.published,
                    bad=t.bad,
                    stale=t.stale,
                    future=t.future,
                    failed=t.failed,
                    last_in_ns=self._wall(t.last_in),
                    last_out_ns=self._wall(t.last_out),
                )
                for name, t in list(self._topics.items())[:256]
            }
            notes = dict(list(self._notes.items())[:256])
            last_in = max((t.last_in for t in self._topics.values() if t.last_in is not None), default=None)
            last_out = max((t.last_out for t in self._topics.values() if t.last_out is not None), default=None)
        return Heartbeat(
            service=self.service,
            pid=os.getpid(),
            host=socket.gethostname()[:256],
            uptime_s=(now - self.started_mono) / 1e9,
            period_s=period_s,
            topics=topics,
            notes=notes,
            last_error=_last_warning.line[:4096],
            last_error_ns=_last_warning.stamp_ns,
            last_input_ns=self._wall(last_in),
            last_output_ns=self._wall(last_out),
            stalled=[s[:256] for s in stalled[:64]],
        )


class Node:
    """One service's presence on the bus: its session, keys, liveliness token and heartbeat."""

    def __init__(self, session: zenoh.Session, keys: Keys, service: str, bus: BusConfig | None = None):
        self.session = session
        self.keys = keys
        self.service = service
        self.bus = bus or BusConfig(robot=keys.robot)
        self.health = Health(service, handler_stall_s=self.bus.handler_stall_s)
        self._stop = threading.Event()
        self._closed = threading.Event()
        self._entities: list[Any] = []
        self._token = session.liveliness().declare_token(keys.health(service))
        self._beat_lock = threading.Lock()
        self._last_beat: tuple[Heartbeat, int] | None = None  # (beat, monotonic ns of its put)
        self._beat_thread: threading.Thread | None = None
        if self.bus.heartbeat_s > 0:
            _install_last_warning()
            self._start_heartbeat()

    def key(self, topic: str) -> str:
        return self.keys.topic(topic)

    def publisher(self, topic: str, message_type: type[M]) -> Publisher[M]:
        zpub = self.session.declare_publisher(
            self.key(topic), encoding=zenoh.Encoding(encoding_of(message_type)), **_qos(topic)
        )
        pub = Publisher(zpub, message_type, self.health, topic)
        self._entities.append(pub)
        return pub

    def subscribe(
        self,
        topic: str,
        message_type: type[M] | None,
        handler: Callable[[M, str], None],
        stamps: StampLimits | None = None,
    ) -> zenoh.Subscriber[None]:
        """Subscribe ``handler(message, key)`` to a topic. ``stamps`` overrides the bus's limits
        for this subscription (``StampLimits.off()`` for a replay at a recording's own time)."""
        limits = StampLimits.for_topic(self.bus, topic) if stamps is None else stamps
        self.health.subscribed(topic)
        key = self.key(topic)
        # a command counts only on its own key: a put on a wildcard that covers it is no command
        exact = key if topic in COMMAND_TOPICS and "*" not in key else None
        callback = safe_callback(
            topic, message_type, handler, self.health, limits if limits.ahead_s or limits.age_s else None, exact
        )
        sub = self.session.declare_subscriber(key, callback)
        self._entities.append(sub)
        return sub

    # ----------------------------------------------------------------- heartbeat
    def _start_heartbeat(self) -> None:
        key = self.keys.beat(self.service)
        encoding = zenoh.Encoding(encoding_of(Heartbeat))
        self._beat_pub = self.session.declare_publisher(
            key, encoding=encoding, congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA
        )
        self._entities.append(self._beat_pub)

        def on_query(query: zenoh.Query) -> None:
            try:
                with self._beat_lock:
                    last = self._last_beat
                if last is not None:
                    beat = last[0].model_copy(update={"beat_age_s": (time.monotonic_ns() - last[1]) / 1e9})
                    query.reply(key, encode(beat), encoding=encoding)
            except Exception:
                log.debug("heartbeat query failed", exc_info=True)

        self._entities.append(self.session.declare_queryable(key, on_query))
        self._beat_once()  # the first beat goes out with the token
        self._beat_thread = threading.Thread(target=self._beat_loop, name=f"{self.service}-heartbeat", daemon=True)
        self._beat_thread.start()

    def _beat_once(self) -> None:
        try:
            beat = self.health.beat(self.bus.heartbeat_s)
            self._beat_pub.put(encode(beat))
            with self._beat_lock:
                self._last_beat = (beat, time.monotonic_ns())
        except Exception:  # the heartbeat never dies; the next period tries again
            if not self._closed.is_set():
                log.debug("heartbeat of %s failed", self.service, exc_info=True)

    def _beat_loop(self) -> None:
        while not self._closed.wait(self.bus.heartbeat_s):
            self._beat_once()

    def queryable(self, topic: str, answer: Callable[[zenoh.Query], Message | None]) -> zenoh.Queryable[None]:
        """Serve GETs on a topic; ``answer`` returns the reply message (None: no reply)."""
        key = self.key(topic)

        def on_query(query: zenoh.Query) -> None:
            token = self.health.enter(topic)
            try:
                reply = answer(query)
                if reply is not None:
                    query.reply(key, encode(reply), encoding=zenoh.Encoding(encoding_of(reply)))
                    self.health.sent(topic)
            except Exception:
                log.exception("queryable %s failed", key)
                self.health.dropped(topic, "failed")
            finally:
                self.health.leave(token)

        q = self.session.declare_queryable(key, on_query)
        self._entities.append(q)
        return q

    def get(self, topic: str, expected: type[M], timeout_s: float = 0.2, parameters: str = "") -> M | None:
        """GET one reply from a queryable; None when nobody answers in time or it is invalid."""
        selector = self.key(topic) + (f"?{parameters}" if parameters else "")
        try:
            for reply in self.session.get(selector, timeout=timeout_s):
                if reply.ok is None:
                    continue
                try:
                    return decode(reply.ok.payload.to_bytes(), expected, selector)
                except DecodeError as exc:
                    log.warning("dropped a bad reply: %s", exc)
        except zenoh.ZError as exc:
            log.warning("GET %s failed: %s", selector, exc)
        return None

    def wait_for_queryable(self, topic: str, timeout_s: float = 5.0) -> bool:
        """Block until a queryable for ``topic`` is reachable (event-driven), or the timeout."""
        querier = self.session.declare_querier(self.key(topic))
        matched = threading.Event()
        listener = querier.declare_matching_listener(_set_when_matching(matched))
        try:
            return _matching(querier.matching_status) or matched.wait(timeout_s)
        finally:
            listener.undeclare()
            querier.undeclare()

    # ----------------------------------------------------------------- lifetime
    def stop(self) -> None:
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def wait_until_stopped(self, timeout_s: float | None = None) -> bool:
        return self._stop.wait(timeout_s)

    def close(self) -> None:
        self._stop.set()
        self._closed.set()
        if self._beat_thread is not None:
            self._beat_thread.join(timeout=2 * self.bus.heartbeat_s + 1)
        for entity in reversed(self._entities):
            try:
                entity.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        try:
            self._token.undeclare()
        except Exception:
            log.debug("token undeclare failed", exc_info=True)


@contextmanager
def stop_on_signals(stop: Callable[[], None]) -> Iterator[None]:
    """Call ``stop`` on SIGINT/SIGTERM inside the block (main thread only); restore after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, lambda *_: stop())
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def open_node(bus: BusConfig, service: str, session: zenoh.Session | None = None) -> Iterator[Node]:
    """A Node for ``service``; its session closes (and SIGINT/SIGTERM stop it) on exit.

    Pass ``session`` to share one already open (tests, in-process demos); it is left open.
    """
    own = session is None
    zsession = open_session(bus) if session is None else session
    node = Node(zsession, Keys(bus.robot), service, bus)
    log.info("%s joined robot %r as %s (connect=%s)", service, bus.robot, bus.mode, bus.connect)
    try:
        with stop_on_signals(node.stop):
            yield node
    finally:
        node.close()
        if own:
            zsession.close()


def free_local_endpoint() -> str:
    """A loopback TCP endpoint on a port that was free a moment ago (tests, demos)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def alive_services(session: zenoh.Session, keys: Keys, timeout_s: float = 1.0) -> list[str]:
    """Names of the services whose liveliness tokens are alive."""
    names = set()
    for reply in session.liveliness().get(keys.health_all, timeout=timeout_s):
        if reply.ok is not None:
            names.add(keys.service_of(str(reply.ok.key_expr)))
    return sorted(names)


def wait_for_service(
    session: zenoh.Session, keys: Keys, service: str, timeout_s: float = 10.0, alive: bool = True
) -> bool:
    """Block until ``service``'s liveliness token appears (or, ``alive=False``, is gone).

    Event-driven: a liveliness subscriber, not polling."""
    done = threading.Event()
    key = keys.health(service)
    wanted = zenoh.SampleKind.PUT if alive else zenoh.SampleKind.DELETE

    def on_change(sample: zenoh.Sample) -> None:
        if sample.kind == wanted:
            done.set()

    sub = session.liveliness().declare_subscriber(key, on_change, history=alive)
    try:
        # already gone: no DELETE will come (the query ends once the routers have answered; a
        # short cut-off took a slow answer through two routers for "gone")
        if not alive and service not in alive_services(session, keys, min(timeout_s, 5.0)):
            return True
        return done.wait(timeout_s)
    finally:
        sub.undeclare()


# --------------------------------------------------------------------------- status


@dataclass
class ServiceHealth:
    """What ``service_health`` concludes about one service."""

    service: str
    state: Literal["alive", "stalled", "gone"]
    reasons: list[str] = field(default_factory=list)
    beat: Heartbeat | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"service": self.service, "state": self.state, "reasons": self.reasons}
        if self.beat is not None:
            beat = self.beat.model_dump(mode="json", exclude={"kind", "schema_version", "service"})
            out.update(beat)
        return out


def service_health(
    session: zenoh.Session,
    keys: Keys,
    timeout_s: float = 1.0,
    missing_s: float = HEARTBEAT_MISSING_S,
    expected: Iterable[str] = (),
) -> dict[str, ServiceHealth]:
    """Alive, stalled or gone, for every service with a liveliness token or a heartbeat (and ``expected``).

    * alive: token present, a heartbeat within ``missing_s``, and the heartbeat reports no stall;
    * stalled: token present but no heartbeat for ``missing_s`` (a frozen process), or the
      heartbeat's own findings (a handler running too long, an expected output missing while
      its inputs arrive) — a service that only reacts to input is never stalled when idle;
    * gone: a heartbeat without a token (leaving), or an ``expected`` service not on the bus.

    Ages are measured on this machine's clock from when beats arrive, never from their stamps.
    A healthy system answers in about one round trip; a frozen service costs up to ``missing_s``.
    """
    beats: dict[str, tuple[Heartbeat, float]] = {}  # service -> (beat, its age in s when it arrived)
    cond = threading.Condition()
    started = time.monotonic()

    def keep(beat: Heartbeat, age_s: float) -> None:
        with cond:
            beats[beat.service] = (beat, age_s)
            cond.notify_all()

    def on_beat(sample: zenoh.Sample) -> None:
        try:
            keep(decode(sample.payload.to_bytes(), Heartbeat, str(sample.key_expr)), 0.0)
        except DecodeError as exc:
            log.debug("ignored a heartbeat: %s", exc)

    sub = session.declare_subscriber(keys.beat_all, on_beat)
    try:
        alive = set(alive_services(session, keys, timeout_s))
        try:
            for reply in session.get(keys.beat_all, timeout=timeout_s):
                if reply.ok is None:
                    continue
                try:
                    beat = decode(reply.ok.payload.to_bytes(), Heartbeat, str(reply.ok.key_expr))
                except DecodeError as exc:
                    log.debug("ignored a heartbeat reply: %s", exc)
                    continue
                keep(beat, beat.beat_age_s)
        except zenoh.ZError as exc:
            log.warning("GET %s failed: %s", keys.beat_all, exc)

        def fresh(name: str) -> bool:
            got = beats.get(name)
            return got is not None and got[1] <= missing_s

        with cond:  # wait (event-driven) for a fresh beat of every live service, up to missing_s in all
            cond.wait_for(lambda: all(fresh(n) for n in alive), max(0.0, started + missing_s - time.monotonic()))
            seen = dict(beats)
    finally:
        sub.undeclare()
    out: dict[str, ServiceHealth] = {}
    for name in sorted(alive | set(seen) | set(expected)):
        got = seen.get(name)
        hb: Heartbeat | None = None if got is None else got[0]
        age_s = 0.0 if got is None else got[1]
        if name not in alive:
            why = "heartbeat without liveliness token (leaving)" if hb is not None else "not on the bus"
            out[name] = ServiceHealth(name, "gone", [why], hb)
        elif hb is None:
            out[name] = ServiceHealth(name, "stalled", [f"no heartbeat for more than {missing_s:g} s"])
        elif age_s > missing_s:
            out[name] = ServiceHealth(name, "stalled", [f"last heartbeat {age_s:.1f} s ago"], hb)
        elif hb.stalled:
            out[name] = ServiceHealth(name, "stalled", list(hb.stalled), hb)
        else:
            out[name] = ServiceHealth(name, "alive", [], hb)
    return out
