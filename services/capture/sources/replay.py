"""An RGS recording folder (``recording.py``) played back as a frame source with its audio."""

from __future__ import annotations

from pathlib import Path

from services.capture.base import AudioSource, CameraCalibration, RgbdFrame
from services.capture.sources.audio import ArrayAudioSource


class ReplaySource:
    """An RGS recording folder played back (offline; the node paces it by ``t_s``)."""

    live = False

    def __init__(self, folder: str | Path, loop: bool = False, chunk_ms: int = 40):
        from services.capture.recording import Recording

        self.recording = Recording(folder)
        self.name = self.recording.intrinsics.source
        self.loop, self.chunk_ms = loop, chunk_ms
        self._i = 0
        self.finished = False

    def open(self) -> CameraCalibration:
        self._i, self.finished = 0, False
        return self.recording.intrinsics

    def read(self) -> RgbdFrame | None:
        rows = self.recording.rows
        if not rows or (self._i >= len(rows) and not self.loop):
            self.finished = True
            return None
        lap, k = divmod(self._i, len(rows))
        f = self.recording.frame(k)
        span = float(rows[-1]["t_s"]) + 1.0 / max(self.recording.fps, 1e-6)
        self._i += 1
        return RgbdFrame(self._i - 1, f.t_s + lap * span, f.color, f.depth)

    def audio(self) -> AudioSource | None:
        pcm = self.recording.audio()
        return None if pcm is None else ArrayAudioSource(pcm, self.chunk_ms, self.name, self.loop)

    def close(self) -> None:
        pass
