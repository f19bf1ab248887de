"""Zenoh sessions for RGS services: config, typed publishers and subscribers, liveliness.

A service does::

    with open_node(bus_config, "motion") as node:
        pub = node.publisher("shift", GazeShift)
        node.subscribe("target", GazeTarget, on_target)
        node.wait_until_stopped()        # SIGINT/SIGTERM

Callbacks run on Zenoh threads; a payload that fails to decode is logged with its key and
dropped, and an exception in a callback is logged — neither escapes into Zenoh.
"""

from __future__ import annotations

import json
import logging
import signal
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Generic, TypeVar

import zenoh

from common.codec import decode, encode, encoding_of
from common.config import BusConfig
from common.errors import ConfigError, DecodeError
from common.keys import Keys
from common.messages import Message

log = logging.getLogger(__name__)
M = TypeVar("M", bound=Message)

# Decisions and commands must not be dropped at the sender; sensor streams may be.
COMMAND_TOPICS = frozenset({"scene", "target", "shift", "estop"})
SENSOR_TOPICS = frozenset({"color", "depth", "audio"})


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
    _apply_security(cfg, bus)
    return cfg


def _apply_security(cfg: zenoh.Config, bus: BusConfig) -> None:
    if bus.tls:
        tls: dict[str, Any] = {"root_ca_certificate": bus.tls.root_ca_certificate, "enable_mtls": bus.tls.enable_mtls}
        if bus.tls.certificate and bus.tls.private_key:
            side = "listen" if bus.mode == "router" else "connect"
            tls[f"{side}_certificate"] = bus.tls.certificate
            tls[f"{side}_private_key"] = bus.tls.private_key
        _insert(cfg, "transport/link/tls", tls)
    if bus.user:
        if not bus.password_file:
            raise ConfigError("bus.password_file: required when bus.user is set")
        try:
            password = Path(bus.password_file).read_text().strip()
        except OSError as exc:
            raise ConfigError(f"bus.password_file: cannot read {bus.password_file}: {exc}") from None
        _insert(cfg, "transport/auth/usrpwd/user", bus.user)
        _insert(cfg, "transport/auth/usrpwd/password", password)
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

    def __init__(self, zpub: zenoh.Publisher, message_type: type[M]):
        self._pub = zpub
        self.message_type = message_type
        self.key = str(zpub.key_expr)

    def put(self, message: M) -> None:
        if not isinstance(message, self.message_type):
            raise TypeError(f"{self.key} publishes {self.message_type.__name__}, not {type(message).__name__}")
        self._pub.put(encode(message))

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


def safe_callback(
    key_hint: str, expected: type[M] | None, handler: Callable[[M, str], None]
) -> Callable[[zenoh.Sample], None]:
    """Wrap ``handler(message, key)`` for Zenoh: decode, validate, and never raise."""

    def callback(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            message = decode(sample.payload.to_bytes(), expected, key)
        except DecodeError as exc:
            log.warning("dropped a bad message: %s", exc)
            return
        try:
            handler(message, key)
        except Exception:  # a service never dies from a callback
            log.exception("handler for %s failed (message dropped)", key_hint)

    return callback


class Node:
    """One service's presence on the bus: its session, keys and liveliness token."""

    def __init__(self, session: zenoh.Session, keys: Keys, service: str):
        self.session = session
        self.keys = keys
        self.service = service
        self._stop = threading.Event()
        self._entities: list[Any] = []
        self._token = session.liveliness().declare_token(keys.health(service))

    def key(self, topic: str) -> str:
        return self.keys.topic(topic)

    def publisher(self, topic: str, message_type: type[M]) -> Publisher[M]:
        zpub = self.session.declare_publisher(
            self.key(topic), encoding=zenoh.Encoding(encoding_of(message_type)), **_qos(topic)
        )
        pub = Publisher(zpub, message_type)
        self._entities.append(pub)
        return pub

    def subscribe(
        self, topic: str, message_type: type[M] | None, handler: Callable[[M, str], None]
    ) -> zenoh.Subscriber[None]:
        sub = self.session.declare_subscriber(self.key(topic), safe_callback(topic, message_type, handler))
        self._entities.append(sub)
        return sub

    def queryable(self, topic: str, answer: Callable[[zenoh.Query], Message | None]) -> zenoh.Queryable[None]:
        """Serve GETs on a topic; ``answer`` returns the reply message (None: no reply)."""
        key = self.key(topic)

        def on_query(query: zenoh.Query) -> None:
            try:
                reply = answer(query)
                if reply is not None:
                    query.reply(key, encode(reply), encoding=zenoh.Encoding(encoding_of(reply)))
            except Exception:
                log.exception("queryable %s failed", key)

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
    node = Node(zsession, Keys(bus.robot), service)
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
        if not alive and service not in alive_services(session, keys, min(timeout_s, 0.5)):
            return True
        return done.wait(timeout_s)
    finally:
        sub.undeclare()
