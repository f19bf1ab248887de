"""Voice activity detection that stays quiet on noise.

webrtcvad alone flags white noise as speech, so the default backend gates its per-frame
decision by two checks computed on the same 30 ms frames:

* energy: a frame must be ``margin_db`` above the noise floor (the 10th percentile of frame
  energies in the buffer, or the lower floor remembered from earlier calls);
* voicing: a speech segment must contain voiced frames — the normalised autocorrelation of
  the pre-emphasised frame peaks above ``voicing`` at a pitch lag of 70–400 Hz. White, pink
  and brown noise stay below ~0.2; voiced speech reaches 0.3–0.7.

Frames that pass are smoothed (hang-over, gap merging, minimum length) into segments in
seconds from the first sample.

The default backend, ``silero``, is the Silero VAD network (the ONNX model shipped inside the
``silero-vad`` wheel, run with onnxruntime; the package itself is never imported, so torch
is not loaded for it). It scores each 32 ms frame (512 samples at 16 kHz, with the 64 samples
before it as context) and carries its recurrent state from frame to frame, so it streams:
``SileroVad.stream()`` takes chunks of any length and keeps the segments found so far.
Frames above ``threshold`` open a segment (padded by ``speech_pad_s``); it closes after
``min_silence_s`` below ``threshold - 0.15``. Unlike the webrtc backend it keeps hearing
speech in broadband noise (white or pink noise at 5 dB SNR) and stays quiet on noise
alone; it costs about 4 ms of one core per second of audio. The model loads on first use.
"""

from __future__ import annotations

import importlib.util
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common.audio import resample
from common.errors import ConfigError, MissingDependency, RejectedInput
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


SILERO_RATE = 16000
SILERO_FRAME = 512  # samples per decision at 16 kHz (32 ms)
SILERO_CONTEXT = 64  # samples of the previous frame the model sees with each frame
SILERO_INSTALL = "pip install silero-vad onnxruntime"
_sessions: dict[tuple[str, int], object] = {}
_sessions_lock = threading.Lock()


def silero_model_path(name: str = "silero_vad.onnx") -> Path:
    """The model file ``name`` inside the installed ``silero-vad`` package (found without
    importing the package, whose import loads torch)."""
    spec = importlib.util.find_spec("silero_vad")
    if spec is None or not spec.submodule_search_locations:
        raise MissingDependency(f"'silero_vad' is not installed: {SILERO_INSTALL}")
    path = Path(next(iter(spec.submodule_search_locations))) / "data" / name
    if not path.is_file():
        raise ConfigError(f"the silero-vad package has no model {name!r} (looked for {path})")
    return path


def _silero_session(path: Path, threads: int) -> object:
    """One onnxruntime session per model file and thread count, shared by every stream
    (``run`` is thread-safe; each stream keeps its own recurrent state)."""
    key = (str(path), int(threads))
    with _sessions_lock:
        if key not in _sessions:
            ort = require("onnxruntime", SILERO_INSTALL)
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = int(threads)
            opts.inter_op_num_threads = 1
            _sessions[key] = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
        return _sessions[key]


class SileroStream:
    """Silero VAD over a stream of 16 kHz int16 chunks of any length (see module doc).

    ``segments``: finished segments [(start_s, end_s)] in seconds from the first sample pushed;
    ``open_start``: start of the segment in progress (None in silence); ``position``: seconds
    scored so far (samples of an unfinished frame wait for the next chunk).
    """

    def __init__(self, session: object, vad: SileroVad):
        self._session, self._vad = session, vad
        self._state = np.zeros((2, 1, 128), np.float32)
        self._context = np.zeros(SILERO_CONTEXT, np.float32)
        self._rest = np.zeros(0, np.float32)
        self._rate = np.array(SILERO_RATE, dtype=np.int64)
        self._frames = 0
        self._silent_since: int | None = None  # first frame below the low threshold in an open segment
        self._open: int | None = None  # start sample of the open segment
        self._last_end = 0  # end sample of the last segment (a new one never starts before it)
        self.segments: list[Segment] = []
        self.last_probability = 0.0

    @property
    def position(self) -> float:
        return self._frames * SILERO_FRAME / SILERO_RATE

    @property
    def open_start(self) -> float | None:
        """Start (s) of the segment in progress, however short it is so far; None in silence."""
        return None if self._open is None else self._open / SILERO_RATE

    @property
    def open_segment(self) -> Segment | None:
        """The segment in progress up to its last speech (s), once it is ``min_speech_s`` long."""
        if self._open is None:
            return None
        end = self._frames if self._silent_since is None else self._silent_since
        end_sample = min(end * SILERO_FRAME + round(self._vad.speech_pad_s * SILERO_RATE), self._frames * SILERO_FRAME)
        if end_sample - self._open < self._vad.min_speech_s * SILERO_RATE:
            return None
        return (round(self._open / SILERO_RATE, 3), round(end_sample / SILERO_RATE, 3))

    def probability(self, frame: np.ndarray) -> float:
        """Speech probability of one 512-sample float frame; advances the recurrent state."""
        x = np.concatenate([self._context, frame])[None, :]
        out, self._state = self._session.run(None, {"input": x, "state": self._state, "sr": self._rate})  # type: ignore[attr-defined]
        self._context = x[0, -SILERO_CONTEXT:]
        return float(out[0, 0])

    def push(self, pcm: np.ndarray, sample_rate: int = SILERO_RATE) -> None:
        """Score the complete frames of ``pcm`` (after what was pushed before)."""
        x = _as_pcm(pcm)
        if sample_rate != SILERO_RATE:
            x = resample(x, sample_rate, SILERO_RATE)
        buf = np.concatenate([self._rest, x.astype(np.float32) / 32768.0])
        n = len(buf) // SILERO_FRAME
        for i in range(n):
            self._step(self.probability(buf[i * SILERO_FRAME : (i + 1) * SILERO_FRAME]))
        self._rest = buf[n * SILERO_FRAME :]

    def _step(self, p: float) -> None:
        v, i = self._vad, self._frames
        self._frames += 1
        self.last_probability = p
        if p >= v.threshold:
            self._silent_since = None
            if self._open is None:
                self._open = max(i * SILERO_FRAME - round(v.speech_pad_s * SILERO_RATE), self._last_end, 0)
        elif self._open is not None and p < v.threshold - v.hysteresis:
            if self._silent_since is None:
                self._silent_since = i
            if (self._frames - self._silent_since) * SILERO_FRAME >= v.min_silence_s * SILERO_RATE:
                self._end(self._silent_since * SILERO_FRAME + round(v.speech_pad_s * SILERO_RATE))

    def _end(self, end: int) -> None:
        start, self._open, self._silent_since = self._open, None, None
        assert start is not None
        end = min(end, self._frames * SILERO_FRAME)
        self._last_end = end
        if end - start >= self._vad.min_speech_s * SILERO_RATE:
            self.segments.append((round(start / SILERO_RATE, 3), round(end / SILERO_RATE, 3)))

    def close(self) -> list[Segment]:
        """End an open segment at the last scored sample; all segments."""
        if self._open is not None:
            end = self._frames if self._silent_since is None else self._silent_since
            self._end(end * SILERO_FRAME + round(self._vad.speech_pad_s * SILERO_RATE))
        return self.segments


@dataclass
class SileroVad:
    """Silero VAD: the ONNX model of the ``silero-vad`` package on onnxruntime (module doc).

    ``threshold``: frame speech probability that opens a segment; it closes after
    ``min_silence_s`` below ``threshold - hysteresis``; segments shorter than
    ``min_speech_s`` are dropped; ``speech_pad_s`` widens each segment on both sides.
    """

    threshold: float = 0.5
    hysteresis: float = 0.15
    min_speech_s: float = 0.12
    min_silence_s: float = 0.25
    speech_pad_s: float = 0.03
    model: str = "silero_vad.onnx"
    threads: int = 1

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold < 1.0 or not 0.0 <= self.hysteresis < self.threshold:
            raise ConfigError(f"silero threshold must be in (0, 1) above its hysteresis, got {self.threshold}")
        self._path = silero_model_path(self.model)
        self._session = _silero_session(self._path, self.threads)

    def stream(self) -> SileroStream:
        """A new stream (fresh recurrent state) on this detector's settings."""
        return SileroStream(self._session, self)

    def segments(self, pcm: np.ndarray, sample_rate: int) -> list[Segment]:
        """Segments of one buffer, scored from a fresh state."""
        stream = self.stream()
        stream.push(pcm, sample_rate)
        return list(stream.close())


VAD_BACKENDS: dict[str, Callable[..., object]] = {"silero": SileroVad, "webrtc": WebRtcGatedVad}
DEFAULT_VAD = "silero"


class VoiceActivityDetector:
    """Speech segments in a buffer of mono int16 samples.

    ``segments(pcm, sr)`` returns [(start_s, end_s), ...] in seconds from the first sample;
    ``is_speech(pcm, sr)`` is True when any segment is found. The webrtc backend keeps a
    slowly rising noise floor across calls, so feed it consecutive windows of one stream.
    Backends that stream (``streams``: silero) also give ``stream()``, which takes chunks
    as they come and keeps its state between them.
    """

    def __init__(self, backend: str = DEFAULT_VAD, **options: object):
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

    @property
    def streams(self) -> bool:
        """Whether the backend scores chunks as they come (``stream()``)."""
        return callable(getattr(self._impl, "stream", None))

    def stream(self) -> SileroStream:
        """A streaming detector (``push(pcm, sr)``, ``segments``, ``open_start``, ``close()``)."""
        if not self.streams:
            raise ConfigError(f"VAD backend {self.backend!r} does not stream; it takes whole buffers")
        return self._impl.stream()  # type: ignore[attr-defined]
