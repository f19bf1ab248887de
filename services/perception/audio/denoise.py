"""Noise suppression before speech recognition: a streaming Wiener filter.

The noise spectrum comes from audio the voice activity detector marked non-voiced (the
stretch just before a voiced segment); the voiced segment is then filtered on 32 ms frames
with 50 % overlap (square-root Hann analysis and synthesis windows, which add up to one):
the gain per frequency bin is the Wiener gain ξ / (1 + ξ) of the a-priori SNR ξ estimated
decision-directed (Ephraim and Malah: ``alpha`` of the last frame's clean estimate, the rest
from this frame's excess power over the noise), never below ``floor`` (−20 dB by default),
which keeps the residual noise smooth instead of "musical". With no noise in the
non-voiced audio (digital silence) the gain is one and the audio passes unchanged.
"""

from __future__ import annotations

import numpy as np

FRAME = 512  # samples at 16 kHz: 32 ms
HOP = FRAME // 2
_WINDOW = np.sqrt(np.hanning(FRAME + 1)[:FRAME])  # periodic: squares add up to one at 50 % overlap
MIN_NOISE_FRAMES = 4


def noise_spectrum(noise: np.ndarray) -> np.ndarray | None:
    """Mean power per frequency bin of ``noise`` (int16 samples), None when it is too short
    (fewer than ``MIN_NOISE_FRAMES`` half-overlapping frames)."""
    x = np.asarray(noise, dtype=np.float64)
    n = (len(x) - FRAME) // HOP + 1
    if n < MIN_NOISE_FRAMES:
        return None
    frames = np.lib.stride_tricks.sliding_window_view(x, FRAME)[::HOP][:n] * _WINDOW
    return np.mean(np.abs(np.fft.rfft(frames, axis=1)) ** 2, axis=0)


class NoiseSuppressor:
    """Streaming Wiener filter: ``process`` returns the filtered samples ready so far (it lags
    the input by at most one hop, 16 ms); ``flush`` returns the rest at the end."""

    def __init__(self, noise_power: np.ndarray, floor: float = 0.1, alpha: float = 0.98):
        self.noise = np.maximum(np.asarray(noise_power, dtype=np.float64), 1e-9)
        self.floor, self.alpha = float(floor), float(alpha)
        self._in = np.zeros(HOP)  # the half frame before the first sample is silence
        self._out = np.zeros(FRAME)  # overlap-add of the frames so far
        self._prev = np.zeros(len(self.noise))  # last frame's |clean|² / noise
        self._skip = HOP  # the first output hop is that half frame of silence
        self._pending = 0  # samples taken in and not given back yet

    def _frame(self, frame: np.ndarray) -> np.ndarray:
        spec = np.fft.rfft(frame * _WINDOW)
        gamma = (spec.real**2 + spec.imag**2) / self.noise
        xi = self.alpha * self._prev + (1.0 - self.alpha) * np.maximum(gamma - 1.0, 0.0)
        gain = np.maximum(xi / (1.0 + xi), self.floor)
        self._prev = gain**2 * gamma
        return np.fft.irfft(spec * gain, FRAME) * _WINDOW

    def _run(self, x: np.ndarray) -> np.ndarray:
        buf = np.concatenate([self._in, x])
        out = []
        start = 0
        while start + FRAME <= len(buf):
            self._out += self._frame(buf[start : start + FRAME])
            out.append(self._out[:HOP].copy())
            self._out = np.concatenate([self._out[HOP:], np.zeros(HOP)])
            start += HOP
        self._in = buf[start:]
        return np.concatenate(out) if out else np.zeros(0)

    @staticmethod
    def _pcm(y: np.ndarray) -> np.ndarray:
        return np.clip(np.round(y), -32768, 32767).astype(np.int16)

    def _emit(self, y: np.ndarray) -> np.ndarray:
        skip, self._skip = min(self._skip, len(y)), max(self._skip - len(y), 0)
        y = y[skip:][: self._pending]
        self._pending -= len(y)
        return self._pcm(y)

    def process(self, pcm: np.ndarray) -> np.ndarray:
        x = np.asarray(pcm, dtype=np.float64)
        self._pending += len(x)
        return self._emit(self._run(x))

    def flush(self) -> np.ndarray:
        """The samples still held (the input is padded with silence to finish its frames)."""
        return self._emit(self._run(np.zeros(FRAME + HOP)))
