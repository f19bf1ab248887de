"""Voice activity detection that stays quiet on noise.

webrtcvad alone flags white noise as speech, so the default backend gates its per-frame
decision by two checks computed on the same 30 ms frames:

* energy: a frame must be ``margin_db`` above the noise floor (the 10th percentile of frame
  energies in the buffer, or the lower floor remembered from earlier calls);
* voicing: a speech segment must contain voiced frames — the normalised autocorrelation of
  the pre-emphasised frame peaks above ``voicing`` at a pitch lag of 70–400 Hz. White, pink
  and brown noise stay below ~0.2; voiced speech reaches 0.3–0.7.

Frames that pass are smoothed (hang-over, gap merging, minimum length) into segments in
seconds from the first sample. ``backend="silero"`` uses the Silero VAD shipped inside
faster-whisper when that package is installed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.audio import resample
from common.errors import ConfigError, RejectedInput
from common.optional import require

log = logging.getLogger(__name__)
Segment = tuple[float, float]
WEBRTC_RATES = (8000, 16000, 32000, 48000)


def _as_pcm(pcm: np.ndarray) -> np.ndarray:
    x = np.asarray(pcm)
    if x.ndim != 1:
        raise RejectedInput(f"VAD expects mono samples (1-D), got shape {x.shape}")
    if x.dtype != np.int16:
        raise RejectedInput(f"VAD expects int16 samples, got {x.dtype}")
    return x


def frame_features(x: np.ndarray, sample_rate: int, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame energy (dBFS) and voicing (0..1) of int16 samples cut in frames of ``frame``."""
    n = len(x) // frame
    f = x[: n * frame].astype(np.float64).reshape(n, frame) / 32768.0
    energy_db = 10.0 * np.log10(np.mean(f * f, axis=1) + 1e-12)
    g = np.concatenate([f[:, :1], f[:, 1:] - 0.97 * f[:, :-1]], axis=1)
    g -= g.mean(axis=1, keepdims=True)
    spec = np.fft.rfft(g, 2 * frame, axis=1)
    ac = np.fft.irfft(np.abs(spec) ** 2, axis=1)[:, :frame]
    lo, hi = sample_rate // 400, min(sample_rate // 70, frame - 1)
    voicing = ac[:, lo:hi].max(axis=1) / (ac[:, 0] + 1e-12)
    return energy_db, voicing


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs where a boolean array is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


@dataclass
class WebRtcGatedVad:
    """webrtcvad gated by energy above the noise floor and by voicing (see module doc)."""

    aggressiveness: int = 2
    frame_ms: int = 30
    margin_db: float = 9.0
    min_level_db: float = -55.0
    voicing: float = 0.3
    min_voiced_frames: int = 3
    hangover_s: float = 0.15
    merge_gap_s: float = 0.25
    min_speech_s: float = 0.12
    _floor_db: float | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.frame_ms not in (10, 20, 30):
            raise ConfigError(f"vad frame_ms must be 10, 20 or 30, got {self.frame_ms}")
        webrtcvad = require("webrtcvad", "pip install webrtcvad-wheels")
        self._vad = webrtcvad.Vad(int(self.aggressiveness))

    def _floor(self, energy_db: np.ndarray) -> float:
        here = float(np.percentile(energy_db, 10))
        remembered = here if self._floor_db is None else min(here, self._floor_db + 1.0)
        self._floor_db = remembered
        return min(here, remembered)

    def segments(self, pcm: np.ndarray, sample_rate: int) -> list[Segment]:
        x = _as_pcm(pcm)
        if sample_rate not in WEBRTC_RATES:
            x, sample_rate = resample(x, sample_rate, 16000), 16000
        frame = sample_rate * self.frame_ms // 1000
        if len(x) < frame:
            return []
        energy_db, voicing = frame_features(x, sample_rate, frame)
        raw = x[: len(energy_db) * frame].tobytes()
        step = frame * 2
        vad = np.array(
            [self._vad.is_speech(raw[i * step : (i + 1) * step], sample_rate) for i in range(len(energy_db))]
        )
        loud = (energy_db >= self._floor(energy_db) + self.margin_db) & (energy_db >= self.min_level_db)
        return self._smooth(vad & loud, voicing >= self.voicing, self.frame_ms / 1000.0)

    def _smooth(self, speech: np.ndarray, voiced: np.ndarray, dt: float) -> list[Segment]:
        hang = int(round(self.hangover_s / dt))
        out: list[list[float]] = []
        for a, b in runs(speech):
            if int(voiced[a:b].sum()) < self.min_voiced_frames:
                continue
            start, end = a * dt, min(b + hang, len(speech)) * dt
            if out and start - out[-1][1] <= self.merge_gap_s:
                out[-1][1] = end
            else:
                out.append([start, end])
        return [(round(s, 3), round(e, 3)) for s, e in out if e - s >= self.min_speech_s]


@dataclass
class SileroVad:
    """Silero VAD as shipped inside faster-whisper (``pip install faster-whisper``)."""

    threshold: float = 0.5
    min_speech_s: float = 0.12
    min_silence_s: float = 0.25

    def __post_init__(self) -> None:
        self._vad = require("faster_whisper.vad", "pip install 'rgs[whisper]'")

    def segments(self, pcm: np.ndarray, sample_rate: int) -> list[Segment]:
        x = resample(_as_pcm(pcm), sample_rate, 16000).astype(np.float32) / 32768.0
        opts = self._vad.VadOptions(
            threshold=self.threshold,
            min_speech_duration_ms=int(self.min_speech_s * 1000),
            min_silence_duration_ms=int(self.min_silence_s * 1000),
        )
        stamps = self._vad.get_speech_timestamps(x, opts)
        return [(round(s["start"] / 16000, 3), round(s["end"] / 16000, 3)) for s in stamps]


VAD_BACKENDS: dict[str, Callable[..., object]] = {"webrtc": WebRtcGatedVad, "silero": SileroVad}


class VoiceActivityDetector:
    """Speech segments in a buffer of mono int16 samples.

    ``segments(pcm, sr)`` returns [(start_s, end_s), ...] in seconds from the first sample;
    ``is_speech(pcm, sr)`` is True when any segment is found. The default backend keeps a
    slowly rising noise floor across calls, so feed it consecutive windows of one stream.
    """

    def __init__(self, backend: str = "webrtc", **options: object):
        try:
            factory = VAD_BACKENDS[backend]
        except KeyError:
            raise ConfigError(f"unknown VAD backend {backend!r}; known: {sorted(VAD_BACKENDS)}") from None
        self.backend = backend
        self._impl = factory(**options)

    def segments(self, pcm: np.ndarray, sample_rate: int) -> list[Segment]:
        return self._impl.segments(pcm, sample_rate)  # type: ignore[attr-defined]

    def is_speech(self, pcm: np.ndarray, sample_rate: int) -> bool:
        return bool(self.segments(pcm, sample_rate))
