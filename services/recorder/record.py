"""The recorder itself: a subscriber on ``rgs/<robot>/**`` that logs each sample to Foxglove channels.

Sinks are chosen by the caller: an MCAP file (``foxglove.open_mcap``), a Foxglove WebSocket
server (``foxglove.start_server``), or both at once, on one ``foxglove.Context`` of its own.
The camera calibration is a queryable (sensor/info), not a stream: the recorder GETs it on a
thread of its own until it answers and logs it like a sample (again with every scene, so a
viewer that joins late, and every cycle of a file, has it).

``start_recording(bus, path)`` runs one in a process that has other work (the demo), with its
own Zenoh session; ``handle.stop()`` closes the file and returns the counts.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.codec import decode
from common.config import BusConfig
from common.errors import ConfigError, DecodeError
from common.messages import CameraInfo, SceneObservation
from services.recorder.channels import FoxgloveChannels

log = logging.getLogger(__name__)
# samples the subscriber's channel holds before the transport waits (never dropped by the recorder)
CHANNEL_CAPACITY = 100_000


def open_mcap(context: Any, path: str | Path, overwrite: bool = False, compression: str = "lz4") -> Any:
    """An MCAP writer on ``context`` at ``path`` (ConfigError when it exists or cannot be made)."""
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    path = Path(path)
    if path.exists() and not overwrite:
        raise ConfigError(f"{path} exists (pass --overwrite to replace it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    codec = {"lz4": MCAPCompression.Lz4, "zstd": MCAPCompression.Zstd, "none": None}[compression]
    options = MCAPWriteOptions(compression=codec, profile="", compression_threads=0)
    try:
        return foxglove.open_mcap(path, allow_overwrite=overwrite, context=context, writer_options=options)
    except Exception as exc:  # the SDK raises its own error types for I/O
        raise ConfigError(f"cannot write {path}: {exc}") from None


def start_view(context: Any, host: str = "127.0.0.1", port: int = 8765, name: str = "rgs") -> Any:
    """A Foxglove WebSocket server on ``context`` (ConfigError when the port cannot be bound)."""
    import foxglove

    try:
        return foxglove.start_server(name=name, host=host, port=port, context=context)
    except Exception as exc:
        raise ConfigError(f"cannot serve the Foxglove view on {host}:{port}: {exc}") from None


@dataclass
class Counts:
    """Samples seen per key: received (all), recorded, dropped as undecodable."""

    received: dict[str, int] = field(default_factory=dict)
    recorded: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        return {
            "received": sum(self.received.values()),
            "recorded": sum(self.recorded.values()),
            "dropped": sum(self.dropped.values()),
            "per_key": {k: self.recorded.get(k, 0) for k in sorted(self.received)},
        }


class Recorder:
    """Subscribes ``node``'s robot's every key and logs each sample to ``channels``."""

    def __init__(self, node: Any, channels: FoxgloveChannels, info_timeout_s: float = 10.0):
        self.node = node
        self.channels = channels
        self.info_timeout_s = info_timeout_s
        self.counts = Counts()
        self._lock = threading.Lock()
        self._info: tuple[CameraInfo, bytes] | None = None
        self._closed = threading.Event()
        self._sub: Any = None
        self._info_thread: threading.Thread | None = None
        self._queue: queue.SimpleQueue[tuple[str, bytes, int] | None] = queue.SimpleQueue()
        self._writer = threading.Thread(target=self._write, name="recorder-writer", daemon=True)
        self._reader: threading.Thread | None = None

    def start(self) -> Recorder:
        import zenoh

        self._writer.start()
        # Samples wait in Zenoh's own channel, not in a Python callback: the transport hands each one
        # over without taking the interpreter lock, so a busy writer (decoding, JPEG encoding) never
        # holds up the transport, where the router drops sensor samples (sent with congestion DROP).
        self._sub = self.node.session.declare_subscriber(
            self.node.keys.everything, zenoh.handlers.FifoChannel(CHANNEL_CAPACITY)
        )
        self._reader = threading.Thread(target=self._read, args=(self._sub,), name="recorder-reader", daemon=True)
        self._reader.start()
        self._info_thread = threading.Thread(target=self._fetch_info, name="recorder-info", daemon=True)
        self._info_thread.start()
        return self

    def _fetch_info(self) -> None:
        from common.codec import encode

        # asked until a capture node answers (it may start long after the recorder, once the
        # services it feeds are up); past info_timeout_s that is said once
        deadline, said = time.monotonic() + self.info_timeout_s, False
        while not self._closed.is_set():
            info = self.node.get("info", CameraInfo, timeout_s=0.5)
            if info is not None:
                payload = encode(info)
                with self._lock:
                    self._info = (info, payload)
                    key = self.node.key("info")
                    self.counts.received[key] = self.counts.received.get(key, 0) + 1
                self._log(self.node.key("info"), info, payload)
                return
            late = time.monotonic() > deadline
            if late and not said:
                said = True
                log.info(
                    "no capture node answered sensor/info in %.0f s: recording without a calibration until one does",
                    self.info_timeout_s,
                )
            self._closed.wait(0.5)

    def _read(self, subscriber: Any) -> None:
        """Takes the samples from the subscriber's channel until it is undeclared (what it still
        holds first) and hands them, with their arrival time, to the writer thread."""
        for sample in subscriber:
            self._on_sample(sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            self._queue.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
        except Exception:  # a recorder never dies from one sample
            log.exception("taking a sample failed")

    def _write(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            key, payload, arrived = item
            try:
                self._record(key, payload, arrived)
            except Exception:
                log.exception("recording a sample of %s failed", key)

    def _record(self, key: str, payload: bytes, arrived: int) -> None:
        with self._lock:
            self.counts.received[key] = self.counts.received.get(key, 0) + 1
        try:
            message = decode(payload, None, key)
        except DecodeError as exc:
            with self._lock:
                self.counts.dropped[key] = self.counts.dropped.get(key, 0) + 1
            log.warning("not recorded: %s", exc)
            return
        self._log(key, message, payload, arrived)
        if isinstance(message, SceneObservation) and self._info is not None:
            info, info_payload = self._info
            self._log(self.node.key("info"), info, info_payload, arrived, count=False)

    def _log(self, key: str, message: Any, payload: bytes, arrived: int | None = None, count: bool = True) -> None:
        if self._closed.is_set():
            return
        self.channels.add(key, message, payload, arrived or time.time_ns())
        if count:
            with self._lock:
                self.counts.recorded[key] = self.counts.recorded.get(key, 0) + 1

    def stop(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
            self._sub = None
        if self._reader is not None:
            self._reader.join(timeout=30)  # the channel's last samples
        self._queue.put(None)  # what arrived before the undeclare is written first
        self._writer.join(timeout=30)
        self._closed.set()


class Session:
    """A running recorder with its sinks; ``close`` stops it and finishes the MCAP file."""

    def __init__(
        self,
        node: Any,
        out: str | Path | None = None,
        port: int | None = None,
        host: str = "127.0.0.1",
        robot_file: str = "head",
        scene_hz: float = 15.0,
        info_timeout_s: float = 10.0,
        overwrite: bool = False,
        compression: str = "lz4",
    ):
        import foxglove

        from common.robot import load_robot

        if out is None and port is None:
            raise ConfigError("the recorder needs an MCAP file (--out) or a view port (--port), or both")
        self.out = None if out is None else Path(out)
        self.context = foxglove.Context()
        self.writer = None if out is None else open_mcap(self.context, out, overwrite, compression)
        try:
            self.server = None if port is None else start_view(self.context, host, port, f"rgs {node.keys.robot}")
        except ConfigError:
            if self.writer is not None:
                self.writer.close()
            raise
        robot = load_robot(robot_file)
        self.channels = FoxgloveChannels(self.context, node.keys.robot, robot.eye_offset_m, scene_hz)
        self.recorder = Recorder(node, self.channels, info_timeout_s).start()

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    def close(self) -> dict[str, Any]:
        self.recorder.stop()
        if self.writer is not None:
            self.writer.close()
        if self.server is not None:
            self.server.stop()
        summary = self.recorder.counts.summary()
        if self.out is not None:
            summary["out"] = str(self.out)
        return summary


class RecordingHandle:
    """What ``start_recording`` returns: ``stop()`` closes the file and returns the counts."""

    def __init__(self, stack: ExitStack, session: Session):
        self._stack = stack
        self.session = session
        self._summary: dict[str, Any] | None = None

    @property
    def port(self) -> int | None:
        return self.session.port

    def stop(self) -> dict[str, Any]:
        if self._summary is None:
            try:
                self._summary = self.session.close()
            finally:
                self._stack.close()
        return self._summary


def start_recording(
    bus: BusConfig, path: str | Path | None, robot_file: str = "head", port: int | None = None, **options: Any
) -> RecordingHandle:
    """Record ``bus``'s robot into the MCAP file ``path`` (and/or a view on ``port``) until ``stop()``.

    Opens a Zenoh session of its own; samples published before this returns are not in the file.
    """
    from common.bus import Node, open_session
    from common.keys import Keys

    # no open_node: its signal handlers would take Ctrl-C from the caller for as long as this runs
    stack = ExitStack()
    try:
        zsession = open_session(bus)
        stack.callback(zsession.close)
        node = Node(zsession, Keys(bus.robot), "recorder")
        stack.callback(node.close)
        session = Session(node, path, port, robot_file=robot_file, **options)
    except BaseException:
        stack.close()
        raise
    return RecordingHandle(stack, session)
