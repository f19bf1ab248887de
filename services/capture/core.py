"""The capture node: one source → sensor/color, sensor/depth, sensor/audio; queryable sensor/info.

The logic (``Capture``) turns source frames and audio into wire messages and hands them to a
sink; the Zenoh wiring (``BusSink`` here, ``serve`` in node.py) is thin. Offline sources (scenario,
replay, WAV) are interleaved in media-time order and paced in real time or, with
``realtime: false``, as fast as the consumer side allows. Live sources run one thread each.
Stamps: ``stamp_ns`` = the wall clock at start + the media time of the frame or first sample.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Protocol

import numpy as np

from common.codec import encode, encoding_of
from common.errors import RgsError
from common.frames import decimate_depth, encode_depth
from common.messages import AudioChunk, CameraInfo, ColorFrame, DepthFrame, Message, now_ns
from services.capture.base import AudioBlock, AudioSource, CameraCalibration, FrameSource, RgbdFrame, ended
from services.capture.settings import Settings as CaptureSettings

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- messages


def camera_info(k: CameraCalibration, robot_model: str = "head") -> CameraInfo:
    """CameraInfo from source intrinsics; T_base_cam from the robot model unless the source has one."""
    T = k.T_base_cam
    if T is None:
        from common.robot import load_robot

        T = load_robot(robot_model).camera.T_base_cam()
    matrix = tuple(tuple(float(v) for v in row) for row in np.asarray(T, dtype=np.float64))
    return CameraInfo(
        width=k.width,
        height=k.height,
        fx=k.fx,
        fy=k.fy,
        cx=k.cx,
        cy=k.cy,
        distortion=list(k.distortion),
        depth_scale=k.depth_scale,
        has_depth=k.has_depth,
        T_base_cam=matrix,
        source=k.source,
    )  # type: ignore[arg-type]


def color_message(frame: RgbdFrame, stamp_ns: int, encoding: str = "jpeg", quality: int = 90) -> ColorFrame:
    """A ColorFrame of an RGB frame: JPEG/PNG compressed (OpenCV) or raw rgb8 rows."""
    import cv2

    rgb = frame.color
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise RgsError(f"frame {frame.index}: colour must be HxWx3 uint8, got {rgb.dtype} {rgb.shape}")
    h, w = rgb.shape[:2]
    if encoding == "rgb8":
        data = np.ascontiguousarray(rgb).tobytes()
    else:
        params = [cv2.IMWRITE_JPEG_QUALITY, quality] if encoding == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
        ok, buf = cv2.imencode(".jpg" if encoding == "jpeg" else ".png", np.ascontiguousarray(rgb[:, :, ::-1]), params)
        if not ok:
            raise RgsError(f"frame {frame.index}: {encoding} encoding failed")
        data = buf.tobytes()
    return ColorFrame(stamp_ns=stamp_ns, index=frame.index, width=w, height=h, encoding=encoding, data=data)  # type: ignore[arg-type]


def depth_message(
    frame: RgbdFrame, stamp_ns: int, depth_scale: float, encoding: str = "raw16", decimation: int = 1
) -> DepthFrame:
    """A DepthFrame (raw16 or lossless png16, optionally decimated) of a frame whose depth is aligned to colour."""
    depth = frame.depth
    if depth is None or depth.ndim != 2 or depth.dtype != np.uint16:
        raise RgsError(f"frame {frame.index}: depth must be HxW uint16")
    if depth.shape != frame.color.shape[:2]:
        raise RgsError(f"frame {frame.index}: depth {depth.shape} is not aligned to colour {frame.color.shape[:2]}")
    depth = decimate_depth(depth, decimation)
    h, w = depth.shape
    return DepthFrame(
        stamp_ns=stamp_ns,
        index=frame.index,
        width=w,
        height=h,
        depth_scale=depth_scale,
        aligned_to_color=True,
        encoding=encoding,  # type: ignore[arg-type]
        data=encode_depth(depth, encoding),
    )


class Rechunker:
    """Cuts a stream of audio blocks into AudioChunks of exactly ``chunk_ms`` (bus rate)."""

    def __init__(self, chunk_ms: int = 40, sample_rate: int = 16000):
        self.size = sample_rate * chunk_ms // 1000
        self.rate = sample_rate
        self._buf = np.zeros(0, np.int16)
        self._t0 = 0.0
        self.index = 0

    def push(self, block: AudioBlock, start_ns: int) -> list[AudioChunk]:
        if len(self._buf) == 0:
            self._t0 = block.t_s
        self._buf = np.concatenate([self._buf, np.asarray(block.pcm, np.int16)])
        out = []
        while len(self._buf) >= self.size:
            piece, self._buf = self._buf[: self.size], self._buf[self.size :]
            stamp = start_ns + int(round(self._t0 * 1e9))
            out.append(
                AudioChunk(stamp_ns=stamp, index=self.index, sample_rate=self.rate, data=piece.astype("<i2").tobytes())
            )
            self.index += 1
            self._t0 += self.size / self.rate
        return out


# --------------------------------------------------------------------------- logic


class Sink(Protocol):
    def put(self, topic: str, message: Message) -> None: ...


class Capture:
    """Reads a frame source (and an audio source) and puts messages into a sink."""

    def __init__(self, settings: CaptureSettings, frames: FrameSource, audio: AudioSource | None, sink: Sink):
        self.settings, self.frames, self.audio, self.sink = settings, frames, audio, sink
        self.start_ns = now_ns()
        self._t0 = time.monotonic()
        self.intrinsics: CameraCalibration | None = None
        self.info: CameraInfo | None = None
        self.counts = {"color": 0, "depth": 0, "audio": 0, "dropped": 0}
        self._chunks = Rechunker(settings.chunk_ms)
        self._lock = threading.Lock()

    def open(self) -> CameraInfo:
        self.intrinsics = self.frames.open()
        self.info = camera_info(self.intrinsics, self.settings.robot_model)
        if self.audio is not None:
            self.audio.open()
        self.start_ns, self._t0 = now_ns(), time.monotonic()
        return self.info

    def close(self) -> None:
        self.frames.close()
        if self.audio is not None:
            self.audio.close()

    def publish_frame(self, frame: RgbdFrame) -> None:
        """Publish one frame; a bad frame is logged and dropped."""
        s, k = self.settings, self.intrinsics
        stamp = self.start_ns + int(round(frame.t_s * 1e9))
        try:
            color = color_message(frame, stamp, s.color_encoding, s.jpeg_quality)
            has_depth = frame.depth is not None and k and k.has_depth
            depth = (
                depth_message(frame, stamp, k.depth_scale, s.depth_encoding, s.depth_decimation) if has_depth else None
            )
        except RgsError as exc:
            self.counts["dropped"] += 1
            log.warning("dropped a frame: %s", exc)
            return
        self.sink.put("color", color)
        self.counts["color"] += 1
        if depth is not None:
            self.sink.put("depth", depth)
            self.counts["depth"] += 1

    def publish_audio(self, block: AudioBlock) -> None:
        with self._lock:
            chunks = self._chunks.push(block, self.start_ns)
        for chunk in chunks:
            self.sink.put("audio", chunk)
            self.counts["audio"] += 1

    def _frames_done(self) -> bool:
        return (
            bool(self.settings.max_frames) and self.counts["color"] + self.counts["dropped"] >= self.settings.max_frames
        )

    def _pace(self, t_s: float, stop: threading.Event) -> bool:
        """Wait until media time ``t_s`` in real-time mode; False when stopped."""
        if self.settings.realtime:
            delay = self._t0 + t_s - time.monotonic()
            if delay > 0 and stop.wait(delay):
                return False
        return not stop.is_set()

    def run_offline(self, stop: threading.Event) -> None:
        """Interleave frames and audio in media-time order (both sources offline)."""
        frame = self.frames.read()
        block = self.audio.read() if self.audio is not None else None
        while (frame is not None or block is not None) and not stop.is_set():
            if frame is not None and (block is None or frame.t_s <= block.t_s):
                if not self._pace(frame.t_s, stop):
                    break
                self.publish_frame(frame)
                frame = None if self._frames_done() else self.frames.read()
                if frame is None and self._frames_done():
                    break
            else:
                if not self._pace(block.t_s, stop):  # type: ignore[union-attr]
                    break
                self.publish_audio(block)  # type: ignore[arg-type]
                block = self.audio.read()  # type: ignore[union-attr]

    def _loop(self, read: Any, publish: Any, source: Any, stop: threading.Event, paced: bool) -> None:
        failures = 0
        while not stop.is_set():
            try:
                item = read()
            except RgsError as exc:
                failures += 1
                if failures in (1, 10) or failures % 100 == 0:
                    log.warning("%s: %s (%d in a row)", getattr(source, "name", "source"), exc, failures)
                continue
            failures = 0
            if item is None:
                if ended(source):
                    return
                continue
            if paced and not self._pace(item.t_s, stop):
                return
            publish(item)
            if publish == self.publish_frame and self._frames_done():
                return

    def run_live(self, stop: threading.Event) -> None:
        """One thread per source; offline parts (e.g. a WAV) are paced in real time."""
        threads = []
        if self.audio is not None:
            t = threading.Thread(
                target=self._loop,
                name="capture-audio",
                daemon=True,
                args=(self.audio.read, self.publish_audio, self.audio, stop, not self.audio.live),
            )
            t.start()
            threads.append(t)
        self._loop(self.frames.read, self.publish_frame, self.frames, stop, not self.frames.live)
        if not self.frames.live or self._frames_done():
            stop.set()
        for t in threads:
            t.join(timeout=2.0)

    def run(self, stop: threading.Event) -> None:
        offline = not self.frames.live and (self.audio is None or not self.audio.live)
        (self.run_offline if offline else self.run_live)(stop)
        log.info("capture finished: %s", self.counts)


# --------------------------------------------------------------------------- Zenoh wiring


class ShmPublisher:
    """A sensor publisher that sends its payloads from a Zenoh shared-memory pool.

    Peers on the same host with shared memory enabled read the frame in place; others get a
    copy over the network as usual. Falls back to plain bytes when the pool is exhausted.
    """

    def __init__(self, session: Any, key: str, message_type: type[Message], pool_bytes: int):
        import zenoh
        from zenoh.shm import ShmProvider

        self._pub = session.declare_publisher(
            key,
            encoding=zenoh.Encoding(encoding_of(message_type)),
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.DATA_LOW,
        )
        self._provider = ShmProvider.default_backend(pool_bytes)
        self.key = key
        self._warned = False

    def put(self, message: Message) -> None:
        from zenoh.shm import GarbageCollect

        data = encode(message)
        try:
            buf = self._provider.alloc(len(data), GarbageCollect())
            buf[:] = data
        except Exception as exc:  # pool exhausted or shm unavailable: send bytes
            if not self._warned:
                log.warning("%s: shared memory allocation failed (%s); sending bytes", self.key, exc)
                self._warned = True
            self._pub.put(data)
            return
        self._pub.put(buf)

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        matched = threading.Event()
        listener = self._pub.declare_matching_listener(lambda st: st.matching and matched.set())
        try:
            return bool(self._pub.matching_status.matching) or matched.wait(timeout_s)
        finally:
            listener.undeclare()

    def undeclare(self) -> None:
        self._pub.undeclare()


class BusSink:
    """Publishes capture messages on the robot's sensor keys (shared memory when configured)."""

    TYPES: dict[str, type[Message]] = {"color": ColorFrame, "depth": DepthFrame, "audio": AudioChunk}

    def __init__(
        self,
        node: Any,
        shared_memory: bool = False,
        pool_mb: int = 64,
        topics: tuple[str, ...] = ("color", "depth", "audio"),
    ):
        self._own: list[ShmPublisher] = []
        self.pubs: dict[str, Any] = {}
        self._health = getattr(node, "health", None)
        for topic in topics:
            if shared_memory and topic in ("color", "depth"):
                pub = ShmPublisher(node.session, node.key(topic), self.TYPES[topic], pool_mb * 1024 * 1024)
                self._own.append(pub)
            else:
                pub = node.publisher(topic, self.TYPES[topic])
            self.pubs[topic] = pub

    def put(self, topic: str, message: Message) -> None:
        pub = self.pubs[topic]
        pub.put(message)
        if isinstance(pub, ShmPublisher) and self._health is not None:
            self._health.sent(topic)  # a Publisher counts its own puts

    def wait_for_subscribers(self, timeout_s: float) -> None:
        if timeout_s <= 0:
            return
        deadline = time.monotonic() + timeout_s
        for topic, pub in self.pubs.items():
            if not pub.wait_for_subscribers(max(deadline - time.monotonic(), 0.0)):
                log.info("no subscriber on %s yet; publishing anyway", topic)

    def close(self) -> None:
        for pub in self._own:
            pub.undeclare()
