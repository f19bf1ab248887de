"""Speech over cycles: who is speaking in each window, and what was said, without stalling it.

Speech recognition is slower than the cycle's 200 ms publishing budget (pocketsphinx runs at
about 0.3× real time), so it runs on its own thread: when a window closes, voice activity is
found over the window (plus the part of an utterance still open from earlier windows); each
utterance that has ended is sent to the recogniser; one still going on stays open. The
transcript of an utterance joins the first scene that closes after recognition finishes,
waiting at most ``asr_wait_s`` for it — so a long sentence is reported as 'speaking' while it
lasts and its text comes with the cycle in which it ends (or the next).

The speaker is the visible person whose mouth moves while the voice is active, more than
when it is not (``services.perception.audio.active_speaker``; a single microphone gives no
direction), decided when the utterance or window closes.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.messages import AudioChunk

log = logging.getLogger(__name__)
MouthSeries = dict[str, list[tuple[int, float]]]  # track id -> [(stamp_ns, mouth openness)]


class SpeechSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    enabled: bool = True
    vad: str = "webrtc"  # voice activity backend of services.perception.audio
    asr: str = "pocketsphinx"  # speech recogniser backend; "none" = voice activity only
    asr_model: str | None = None  # model directory of a better recogniser, if it needs one
    vocabulary: list[str] = Field(default_factory=list)  # words to favour (object labels are added)
    asr_wait_s: float = Field(0.08, ge=0)
    hangover_s: float = Field(0.3, ge=0)  # silence after which an utterance has ended
    max_utterance_s: float = Field(8.0, gt=0)
    pre_roll_s: float = Field(0.15, ge=0)
    buffer_s: float = Field(20.0, gt=0)


class AudioBuffer:
    """Recent audio chunks placed by their stamps (one sample rate; gaps are silence)."""

    def __init__(self, keep_s: float = 20.0):
        self.keep_ns = int(keep_s * 1e9)
        self.chunks: deque[tuple[int, np.ndarray]] = deque()
        self.sample_rate: int | None = None

    def add(self, chunk: AudioChunk) -> bool:
        """Store a chunk; False (logged) when it cannot be used."""
        if len(chunk.data) % 2:
            log.warning("audio chunk %d has an odd byte count (%d): dropped", chunk.index, len(chunk.data))
            return False
        if self.sample_rate is None:
            self.sample_rate = chunk.sample_rate
        elif chunk.sample_rate != self.sample_rate:
            log.warning("audio chunk %d is %d Hz, the stream is %d Hz: dropped", chunk.index, chunk.sample_rate, self.sample_rate)
            return False
        self.chunks.append((chunk.stamp_ns, np.frombuffer(chunk.data, dtype="<i2").astype(np.int16)))
        while self.chunks and self.chunks[0][0] < chunk.stamp_ns - self.keep_ns:
            self.chunks.popleft()
        return True

    def between(self, start_ns: int, end_ns: int) -> np.ndarray:
        """int16 samples of [start_ns, end_ns) (zeros where nothing was received)."""
        if self.sample_rate is None or end_ns <= start_ns:
            return np.zeros(0, dtype=np.int16)
        sr = self.sample_rate
        n = int((end_ns - start_ns) * sr // 1_000_000_000)
        out = np.zeros(n, dtype=np.int16)
        for stamp, samples in self.chunks:
            offset = int((stamp - start_ns) * sr // 1_000_000_000)
            a, b = max(0, offset), min(n, offset + len(samples))
            if a < b:
                out[a:b] = samples[a - offset : b - offset]
        return out


@dataclass
class Utterance:
    start_ns: int
    end_ns: int
    speaker: str | None


@dataclass
class SpeechResult:
    """What one window heard: voiced intervals (ns), the speaker then, and finished transcripts."""

    voiced: list[tuple[int, int]] = field(default_factory=list)
    speaker: str | None = None
    texts: list[tuple[str, str | None, int]] = field(default_factory=list)  # (text, speaker, start_ns)
    timings_ms: dict[str, float] = field(default_factory=dict)


def choose_speaker(series: MouthSeries, intervals: list[tuple[int, int]]) -> str | None:
    """The track whose mouth moves during the voiced intervals (ns) more than outside them.

    Uses ``services.perception.audio.active_speaker`` on one clock (seconds from the first
    mouth sample or interval).
    """
    from services.perception.audio import active_speaker

    if not intervals:
        return None
    origin = min([a for a, _ in intervals] + [t for samples in series.values() for t, _ in samples[:1]])
    segments = [((a - origin) / 1e9, (b - origin) / 1e9) for a, b in intervals]
    mouths = {track: [((t - origin) / 1e9, v) for t, v in samples] for track, samples in series.items()}
    speaker = active_speaker(segments, mouths)
    return None if speaker is None else str(speaker)


class SpeechTracker:
    """Voice activity per window and recognition on a worker thread (see module doc)."""

    def __init__(self, settings: SpeechSettings | None = None):
        self.settings = settings or SpeechSettings()
        self.buffer = AudioBuffer(self.settings.buffer_s)
        self._vad = None
        self._asr = None
        self._disabled_reason: str | None = None if self.settings.enabled else "disabled in config"
        self._open_start_ns: int | None = None
        self._pending: list[tuple[Future, Utterance]] = []
        self._executor: ThreadPoolExecutor | None = None

    def _load(self) -> bool:
        if self._disabled_reason is not None:
            return False
        if self._vad is None:
            try:
                from services.perception.audio import VoiceActivityDetector

                self._vad = VoiceActivityDetector(self.settings.vad)
                self._asr = self._make_recognizer()
            except Exception as exc:  # a missing audio stack disables speech, never the cycle
                self._disabled_reason = f"{type(exc).__name__}: {exc}"
                log.warning("speech is off: %s", self._disabled_reason)
                return False
        return True

    def _make_recognizer(self):
        if self.settings.asr == "none":
            return None
        from services.perception.audio import make_recognizer

        kwargs = {"model_dir": self.settings.asr_model} if self.settings.asr_model else {}
        return make_recognizer(self.settings.asr, **kwargs)

    @property
    def active(self) -> bool:
        return self._load()

    def warm_up(self) -> None:
        """Load the voice activity detector and the recogniser now (not in the first cycle)."""
        if self._load() and self._asr is not None:
            self._asr.transcribe(np.zeros(1600, dtype=np.int16), 16000, [])

    def add(self, chunk: AudioChunk) -> None:
        self.buffer.add(chunk)

    def close_window(self, start_ns: int, end_ns: int, mouths: MouthSeries, vocabulary: list[str]) -> SpeechResult:
        """Voice activity of [start_ns, end_ns), utterances sent to recognition, transcripts done."""
        result = SpeechResult()
        if not self._load() or self.buffer.sample_rate is None:
            return result
        t0 = time.perf_counter()
        sr = self.buffer.sample_rate
        buf_start = min(start_ns, self._open_start_ns) if self._open_start_ns is not None else start_ns
        pcm = self.buffer.between(buf_start, end_ns)
        segments = [(buf_start + int(a * 1e9), buf_start + int(b * 1e9)) for a, b in self._vad.segments(pcm, sr)]
        result.timings_ms["vad"] = (time.perf_counter() - t0) * 1e3
        self._open_start_ns = None
        submitted = []
        hang = int(self.settings.hangover_s * 1e9)
        for a, b in segments:
            ongoing = b >= end_ns - hang and (end_ns - a) < self.settings.max_utterance_s * 1e9
            if ongoing:
                self._open_start_ns = a
            else:
                submitted.append(self._submit(Utterance(a, min(b, end_ns), choose_speaker(mouths, [(a, b)])), vocabulary, sr))
        result.voiced = [(max(a, start_ns), min(b, end_ns)) for a, b in segments if b > start_ns and a < end_ns]
        result.speaker = choose_speaker(mouths, result.voiced) if result.voiced else None
        t1 = time.perf_counter()
        result.texts = self._collect([f for f in submitted if f is not None])
        result.timings_ms["asr_wait"] = (time.perf_counter() - t1) * 1e3
        return result

    def _submit(self, utt: Utterance, vocabulary: list[str], sr: int) -> Future | None:
        if self._asr is None:
            return None
        pre = int(self.settings.pre_roll_s * 1e9)
        pcm = self.buffer.between(utt.start_ns - pre, utt.end_ns)
        words = sorted({*self.settings.vocabulary, *vocabulary})
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="asr")
        future = self._executor.submit(self._transcribe, pcm, sr, words)
        self._pending.append((future, utt))
        return future

    def _transcribe(self, pcm: np.ndarray, sr: int, vocabulary: list[str]) -> str:
        out = self._asr.transcribe(pcm, sr, vocabulary)
        return str(getattr(out, "text", out) or "").strip()

    def _collect(self, fresh: list[Future]) -> list[tuple[str, str | None, int]]:
        if fresh:
            wait(fresh, timeout=self.settings.asr_wait_s)
        texts, still = [], []
        for future, utt in self._pending:
            if not future.done():
                still.append((future, utt))
                continue
            try:
                text = future.result()
            except Exception:  # a recogniser failure costs one utterance, not the cycle
                log.exception("speech recognition failed for an utterance of %.2f s", (utt.end_ns - utt.start_ns) / 1e9)
                continue
            if text:
                texts.append((text, utt.speaker, utt.start_ns))
        self._pending = still
        return texts

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None
