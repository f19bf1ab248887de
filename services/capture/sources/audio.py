"""Audio sources: an in-memory track, a WAV file, a microphone (sounddevice, imported on use)."""

from __future__ import annotations

import logging
import queue
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.audio import BUS_RATE, load_bus_audio, resample
from common.errors import DeviceError
from common.optional import require
from services.capture.base import AudioBlock

log = logging.getLogger(__name__)


class ArrayAudioSource:
    """Blocks of ``chunk_ms`` from an in-memory 16 kHz track (offline: paced by the node)."""

    live = False
    sample_rate = BUS_RATE

    def __init__(self, pcm: np.ndarray, chunk_ms: int = 40, name: str = "array", loop: bool = False):
        self.pcm = np.asarray(pcm, dtype=np.int16)
        self.chunk = max(1, BUS_RATE * chunk_ms // 1000)
        self.name, self.loop = name, loop
        self._pos = 0
        self._offset_s = 0.0
        self.finished = False

    def open(self) -> None:
        self._pos, self._offset_s, self.finished = 0, 0.0, False

    def read(self) -> AudioBlock | None:
        if self._pos >= len(self.pcm):
            if not self.loop or len(self.pcm) == 0:
                self.finished = True
                return None
            self._offset_s += len(self.pcm) / BUS_RATE
            self._pos = 0
        block = self.pcm[self._pos : self._pos + self.chunk]
        t = self._offset_s + self._pos / BUS_RATE
        self._pos += len(block)
        return AudioBlock(t, block, BUS_RATE)

    def close(self) -> None:
        pass


def wav_source(path: str | Path, chunk_ms: int = 40, loop: bool = False) -> ArrayAudioSource:
    """A WAV file played as the microphone (ConfigError names a missing or corrupt file)."""
    return ArrayAudioSource(load_bus_audio(path), chunk_ms, f"wav:{Path(path).name}", loop)


class MicrophoneSource:
    """A microphone through sounddevice (PortAudio): 16 kHz mono int16 blocks.

    When the device refuses 16 kHz it is opened at its default rate and resampled.
    Overflows reported by PortAudio are logged (samples were lost).
    """

    live = True
    sample_rate = BUS_RATE

    def __init__(self, device: str | int | None = None, chunk_ms: int = 40):
        self._sd = require("sounddevice", "pip install 'rgs[audio]' (and the PortAudio library)")
        self.device, self.chunk_ms = device, chunk_ms
        self.name = f"microphone:{device if device is not None else 'default'}"
        self._queue: queue.Queue[tuple[float, np.ndarray]] = queue.Queue(maxsize=200)
        self._stream: Any = None
        self._rate = BUS_RATE
        self._t0 = 0.0

    def _callback(self, data: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
        if status:
            log.warning("microphone: %s", status)
        try:
            self._queue.put_nowait((time.monotonic() - self._t0 - frames / self._rate, data[:, 0].copy()))
        except queue.Full:
            log.warning("microphone: consumer too slow, a block was dropped")

    def open(self) -> None:
        try:
            self._sd.check_input_settings(device=self.device, channels=1, dtype="int16", samplerate=BUS_RATE)
        except Exception:  # PortAudio raises its own error types
            info = self._sd.query_devices(self.device, "input")
            self._rate = int(info["default_samplerate"])
            log.info("microphone does not take 16 kHz; opening at %d Hz and resampling", self._rate)
        self._t0 = time.monotonic()
        try:
            self._stream = self._sd.InputStream(
                device=self.device,
                channels=1,
                dtype="int16",
                samplerate=self._rate,
                blocksize=self._rate * self.chunk_ms // 1000,
                callback=self._callback,
            )
            self._stream.start()
        except Exception as exc:
            raise DeviceError(f"cannot open microphone {self.device!r}: {exc}") from None

    def read(self) -> AudioBlock | None:
        try:
            t, pcm = self._queue.get(timeout=1.0)
        except queue.Empty:
            return None
        return AudioBlock(max(t, 0.0), resample(pcm, self._rate, BUS_RATE), BUS_RATE)

    def close(self) -> None:
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()
            self._stream = None
