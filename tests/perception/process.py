"""A real perception process on a real ``rgs router``, fed by a separate client session, for
the perception hardening tests: frames and audio put on sensor/* as any capture would, the
scenes it publishes collected, its log lines read back."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zenoh

from common.codec import encode, encoding_of
from common.messages import AudioChunk, ColorFrame, SceneObservation
from tests.hardening.service import ServiceProcess

S = 1_000_000_000
# cheap models: the tests are about timing and input, not about what is seen
LIGHT = ["--faces", "haar", "--models-landmarks", "none", "--pose", "none", "--models-hands", "none"]
LIGHT += ["--masks", "none", "--objects", "none"]


def frame_rgb(width: int = 320, height: int = 240, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 255, (height, width, 3), dtype=np.uint8)


class Perception(ServiceProcess):
    """``rgs run perception`` with ``flags``; the bus's own stamp check is off (``RGS_STAMP_AHEAD_S=0``)
    so that what is tested is perception's own handling of the stamps."""

    def __init__(
        self, endpoint: str, log_path: Path, flags: list[str], speech: bool = False, env: dict[str, str] | None = None
    ):
        env = {"RGS_STAMP_AHEAD_S": "0", "RGS_STAMP_AGE_S": "0", **(env or {})}
        if not speech:
            env["RGS_PERCEPTION_SPEECH"] = '{"enabled": false}'
        super().__init__("perception", endpoint, log_path, flags, env)
        self.scenes: queue.Queue[SceneObservation] = queue.Queue()
        self.node.subscribe("scene", SceneObservation, lambda msg, key: self.scenes.put(msg))
        self.up(60.0)
        self._keys = {t: self.node.key(t) for t in ("color", "depth", "audio")}

    def put(self, topic: str, message, drop: bool = False) -> None:
        """One message on sensor/<topic> (the wire bytes as capture sends them), waiting instead of
        dropping unless ``drop`` (a camera's QoS: dropped under congestion)."""
        self.node.session.put(
            self._keys[topic],
            encode(message),
            encoding=zenoh.Encoding(encoding_of(message)),
            congestion_control=zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.DATA_LOW if drop else zenoh.Priority.DATA,
        )

    def next_scene(self, timeout_s: float = 20.0) -> SceneObservation:
        try:
            return self.scenes.get(timeout=timeout_s)
        except queue.Empty:
            raise AssertionError(f"no scene in {timeout_s} s; log:\n{self.log()[-4000:]}") from None


class FrameFeeder:
    """Colour frames at ``fps``, stamped with the sender's clock as they are sent (a live camera);
    ``stamp``, when set, turns the send time (ns) into the stamp (a camera with a clock of its own)."""

    def __init__(self, perception: Perception, fps: float = 10.0, rgb: np.ndarray | None = None):
        self.perception, self.period = perception, 1.0 / fps
        self.stamp: Callable[[int], int] | None = None
        self.rgb = frame_rgb() if rgb is None else rgb
        self.index = 0
        self.sent: list[int] = []  # stamps
        self._stop = threading.Event()
        self._running = threading.Event()  # cleared: paused (a camera that sends nothing for a while)
        self._running.set()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def frame(self, stamp_ns: int) -> ColorFrame:
        h, w = self.rgb.shape[:2]
        return ColorFrame(
            index=self.index, stamp_ns=stamp_ns, width=w, height=h, encoding="rgb8", data=self.rgb.tobytes()
        )

    def start(self) -> FrameFeeder:
        self._thread.start()
        return self

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            if not self._running.is_set():
                self._stop.wait(0.01)
                next_t = time.monotonic()
                continue
            stamp = time.time_ns() if self.stamp is None else self.stamp(time.time_ns())
            self.perception.put("color", self.frame(stamp), drop=True)
            self.sent.append(stamp)
            self.index += 1
            next_t += self.period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def pause(self) -> None:
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


def audio_chunks(pcm: np.ndarray, start_ns: int, rate: int = 16000, chunk: int = 640, first_index: int = 0):
    """``pcm`` as the bus's 40 ms chunks from ``start_ns``: [(chunk, stamp)]."""
    out = []
    for n, k in enumerate(range(0, len(pcm) - chunk + 1, chunk)):
        stamp = start_ns + k * S // rate
        data = pcm[k : k + chunk].astype("<i2").tobytes()
        out.append(AudioChunk(index=first_index + n, stamp_ns=stamp, sample_rate=rate, data=data))
    return out
