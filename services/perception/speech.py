"""Speech over cycles: who is speaking in each window and what was said in it, in time.

Voice activity streams too (the default Silero backend): each chunk is scored as it comes
(``VoiceTrack``), so the segments of a window are known when it closes. The scoring runs on
its own thread (``VoiceThread``), fed every chunk in order, so the caller (perception's frame
worker) only queues chunks; when a window closes, the thread is asked for the segments once it
has scored every chunk queued before the request, so a window sees exactly the segments it
would have seen had the chunks been scored on the caller's thread. The voice thread hands each
scored chunk, with the onset of the voiced segment in progress at it, to the recogniser's
thread in the same order.

Recognition is gated by voice: audio chunks go to a worker thread that feeds a streaming
recogniser (pocketsphinx searches as it is fed). A stream opens only when the voice activity
detector finds speech, with ``pre_roll_s`` of audio from before the onset, stays open across
windows while that voiced segment goes on, and is finished when the segment ends; its words
are kept until a window takes them. The recogniser thus hears voiced segments only, so
noise alone never reaches it and yields no words. (With the webrtc backend, which only takes
whole buffers, a stream opens when the sound rises above the room's noise floor instead and
runs until a window ends in silence, and voice activity is found over each window's buffer
plus the part of an utterance still open from earlier windows.) When a window closes, the worker
is asked for the words recognised up to the window's end, waiting at most ``asr_wait_s``
(the worker is normally only a chunk behind, so this costs a few milliseconds), and not at
all when the audio still to be searched before the request (the open stream's first audio,
which the recogniser holds until it has its cepstral mean, and the chunks queued) would take
longer, at the rate the worker measures on those searches: those words come with the next
window. Words that ended inside the window and lie in its voiced audio are the window's
transcript. A sentence
spoken across two windows is therefore split between their scenes, each part in the scene of
the cycle in which it was said. When a window ends in silence the stream is finished (final hypothesis) and its last words go to that
window; the next stream starts with the vocabulary of the latest scene.

Vocabulary: by default (``language_model: combined``) every stream is decoded twice, with the
recogniser's general language model and with a combined one (a scene language model mixed
with general English), and the general model's words are taken except where the combined
one heard a scene word (``asr.MergedStream``). The scene LM holds the configured
``vocabulary``, perception's own colour and size words of this scene's objects and people
("small red object" → small, red), everyday object names (``HOUSEHOLD_OBJECTS``) and the
common words and deictic phrases of the setting ("look at", "this", "that", "here").

Noise: the audio of a stream is Wiener-filtered against the spectrum of the non-voiced audio
just before its segment (``denoise``; the voice gate keeps it), so broadband room noise is
mostly gone before the recogniser hears the segment.

The speaker is the visible person whose mouth moves while the voice is active, more than
when it is not (``services.perception.audio.active_speaker``; a single microphone gives no
direction), decided per voiced segment.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from common.errors import MissingDependency
from common.messages import AudioChunk

log = logging.getLogger(__name__)
MouthSeries = dict[str, list[tuple[int, float]]]  # track id -> [(stamp_ns, mouth openness)]
S = 1_000_000_000
VOICE_WAIT_S = 10.0  # longest a window waits for the voice thread to score the chunks before it


class SpeechSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    enabled: bool = Field(
        True, description="voice activity and speech recognition at all", json_schema_extra={"flag": "--speech"}
    )
    vad: str = Field(
        "silero",
        description="voice activity backend of services.perception.audio: silero (streams; hears speech in noise) | webrtc",
    )
    asr: str = Field(
        "pocketsphinx", description="speech recogniser: pocketsphinx | whisper | none (voice activity only)"
    )
    asr_process: bool = Field(
        True,
        description="pocketsphinx decodes in a process of its own (its binding keeps the interpreter lock while"
        " decoding, which stalls the image side); off: in a thread of the service",
    )
    asr_model: str | None = Field(
        None,
        description="model folder of a recogniser that needs one (whisper: a CTranslate2 model)",
        json_schema_extra={"metavar": "DIR"},
    )
    vocabulary: list[str] = Field(
        default_factory=list, description="phrases to favour, comma-separated (object labels are added)"
    )
    language_model: str = Field(
        "combined",
        description="combined (general English with the scene's words favoured; both is the same) | scene | general"
        " (see services.perception.audio.asr.open_stream)",
    )
    scene_word_posterior: float = Field(
        0.3,
        ge=0,
        le=1,
        description="combined language model: a scene word goes into the general model's words when its"
        " posterior is at least this",
    )
    denoise: bool = Field(
        True,
        description="Wiener noise suppression of each voiced segment against the non-voiced audio before it",
    )
    denoise_floor: float = Field(
        0.1, gt=0, le=1, description="lowest gain of the noise suppression (0.1: at most -20 dB of attenuation)"
    )
    asr_wait_s: float = Field(
        0.08, ge=0, description="longest wait at a window close for the recogniser to catch up, in s"
    )
    word_guard_s: float = Field(
        0.05, ge=0, description="a word must end this long before the window's end to count in it, in s"
    )
    partial_hold_words: int = Field(
        1,
        ge=0,
        description="the newest words of a stream still open at a window's end wait for the next window"
        " when they ended within partial_hold_s of it (they may still change)",
    )
    partial_hold_s: float = Field(0.15, ge=0, description="see partial_hold_words: how close to the window's end, in s")
    gate_db: float = Field(
        6.0,
        ge=0,
        description="webrtc backend: a recognition stream opens when a chunk is this far above the noise floor, in dB",
    )
    hangover_s: float = Field(0.3, ge=0, description="silence after which an utterance has ended, in s")
    max_utterance_s: float = Field(8.0, gt=0, description="longest utterance kept open across windows, in s")
    pre_roll_s: float = Field(
        0.15, ge=0, description="audio from before its opening fed to a new recognition stream, in s (0.3 at least)"
    )
    buffer_s: float = Field(20.0, gt=0, description="audio kept for voice activity, in s")


RATE_SWITCH_S = 1.0  # audio at a new sample rate, with none at the old in between, that switches the stream
AUDIO_GONE_S = 1.0  # audio this far behind a window's end is not waited for (the microphone stopped or lags)


class AudioBuffer:
    """Recent audio chunks placed by their stamps (one sample rate; gaps are silence).

    The stream's rate is its first non-empty chunk's, and a chunk at another rate is dropped;
    ``RATE_SWITCH_S`` of audio in a row at one new rate (a microphone that really switched mode)
    makes that the stream's rate, so one stray chunk cannot lock the stream to a wrong rate."""

    def __init__(self, keep_s: float = 20.0):
        self.keep_ns = int(keep_s * 1e9)
        self.chunks: deque[tuple[int, np.ndarray]] = deque()
        self.sample_rate: int | None = None
        self._other: tuple[int, float] | None = None  # (rate, seconds in a row) of chunks at another rate

    def add(self, chunk: AudioChunk) -> bool:
        """Store a chunk; False (logged) when it cannot be used."""
        if len(chunk.data) % 2:
            log.warning("audio chunk %d has an odd byte count (%d): dropped", chunk.index, len(chunk.data))
            return False
        if not chunk.data:
            return False
        if self.sample_rate is not None and chunk.sample_rate != self.sample_rate and not self._switched(chunk):
            log.warning(
                "audio chunk %d is %d Hz, the stream is %d Hz: dropped",
                chunk.index,
                chunk.sample_rate,
                self.sample_rate,
            )
            return False
        self._other = None
        self.sample_rate = chunk.sample_rate
        self.chunks.append((chunk.stamp_ns, np.frombuffer(chunk.data, dtype="<i2").astype(np.int16)))
        while self.chunks and self.chunks[0][0] < chunk.stamp_ns - self.keep_ns:
            self.chunks.popleft()
        return True

    def _switched(self, chunk: AudioChunk) -> bool:
        """Whether ``chunk`` completes ``RATE_SWITCH_S`` in a row at its rate (the stream then
        restarts at that rate: the chunks at the old one are let go)."""
        _, seconds = self._other if self._other is not None and self._other[0] == chunk.sample_rate else (0, 0.0)
        seconds += len(chunk.data) / 2 / chunk.sample_rate
        self._other = (chunk.sample_rate, seconds)
        if seconds < RATE_SWITCH_S:
            return False
        log.warning("audio is %d Hz now (was %d Hz): the stream restarts", chunk.sample_rate, self.sample_rate)
        self.chunks.clear()
        return True

    def heard_until_ns(self) -> int | None:
        """Stamp just past the latest chunk stored (None: none yet)."""
        if not self.chunks or self.sample_rate is None:
            return None
        stamp, samples = self.chunks[-1]
        return stamp + len(samples) * 1_000_000_000 // self.sample_rate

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


class EnergyGate:
    """Opens on a chunk louder than the running noise floor (10th percentile of the last
    ``keep`` chunk levels) by ``margin_db``; keeps ``pre_roll`` chunks to feed first. Used
    with VAD backends that do not stream; an open stream runs until a window finishes it."""

    noise = None  # no voice activity per chunk: no audio known to be non-voiced

    def __init__(self, margin_db: float = 6.0, keep: int = 375, pre_roll: int = 8, min_level_db: float = -65.0):
        self.margin_db, self.min_level_db = margin_db, min_level_db
        self.levels: deque[float] = deque(maxlen=keep)
        self.recent: deque[tuple[int, np.ndarray]] = deque(maxlen=pre_roll)

    def push(
        self, stamp_ns: int, pcm: np.ndarray, voiced_from: int | None = None
    ) -> list[tuple[int, np.ndarray]] | None:
        """None while closed; the pre-roll and this chunk when it opens (``voiced_from`` unused)."""
        x = pcm.astype(np.float64) / 32768.0
        level = 10.0 * np.log10(float(np.mean(x * x)) + 1e-12) if len(x) else -120.0
        floor = float(np.percentile(self.levels, 10)) if len(self.levels) >= 5 else level
        self.levels.append(level)
        self.recent.append((stamp_ns, pcm))
        if level >= floor + self.margin_db and level >= self.min_level_db:
            out = list(self.recent)
            self.recent.clear()
            return out
        return None

    def restart(self) -> None:
        """A break in the audio: the chunks kept from before it are not fed."""
        self.recent.clear()

    def keeps(self, opened_at: int | None, voiced_from: int | None) -> bool:
        """Whether an open stream goes on (always: the window close finishes it)."""
        return True


class VoiceGate:
    """Opens when the voice activity detector finds speech: ``voiced_from`` is the start (ns)
    of the voiced segment in progress at a chunk (None in silence). The stream then gets the
    kept chunks from ``pre_roll_s`` before that start, and ends with its segment."""

    def __init__(self, pre_roll_s: float = 0.15, keep: int = 40, rate: int = 16000):
        self.pre_roll_ns, self.rate = int(pre_roll_s * S), rate
        self.recent: deque[tuple[int, np.ndarray]] = deque(maxlen=keep)
        self.noise: np.ndarray | None = None  # the non-voiced audio before the last opening

    def push(
        self, stamp_ns: int, pcm: np.ndarray, voiced_from: int | None = None
    ) -> list[tuple[int, np.ndarray]] | None:
        self.recent.append((stamp_ns, pcm))
        if voiced_from is None:
            return None
        first = voiced_from - self.pre_roll_ns
        out = [(t, x) for t, x in self.recent if t + len(x) * S // self.rate > first]
        before = [x for t, x in self.recent if t + len(x) * S // self.rate <= first]
        self.noise = np.concatenate(before) if before else None
        self.recent.clear()
        return out

    def restart(self) -> None:
        """A break in the audio: the chunks kept from before it are neither fed nor taken as noise."""
        self.recent.clear()

    def keeps(self, opened_at: int | None, voiced_from: int | None) -> bool:
        """Whether a stream opened at the onset ``opened_at`` goes on: its segment still does."""
        return voiced_from is not None and voiced_from == opened_at


class VoiceTrack:
    """A streaming voice activity detector over the bus's chunks, its segments in sensor time.

    Chunks are fed in order; a gap up to ``max_gap_s`` is fed as silence, a longer one (or a
    jump back) starts a new stream; overlaps are cut. ``segments(since_ns)``: finished
    segments and the one in progress (ns); ``open_start_ns``: start of the segment in
    progress, however short (None in silence).
    """

    def __init__(self, make_stream, keep_s: float = 20.0, max_gap_s: float = 0.5, jitter_s: float = 0.002):
        self.make_stream = make_stream
        self.keep_ns, self.max_gap_ns, self.jitter_ns = int(keep_s * S), int(max_gap_s * S), int(jitter_s * S)
        self.stream = None
        self.origin_ns = 0
        self.next_ns: int | None = None  # stamp just past the last fed sample
        self.done: deque[tuple[int, int]] = deque()
        self._taken = 0  # segments of the current stream already in ``done``

    def _ns(self, seconds: float) -> int:
        return self.origin_ns + int(round(seconds * S))

    def _collect(self) -> None:
        found = self.stream.segments  # type: ignore[attr-defined]
        self.done.extend((self._ns(a), self._ns(b)) for a, b in found[self._taken :])
        self._taken = len(found)

    def _end_stream(self) -> None:
        if self.stream is not None:
            self.stream.close()  # type: ignore[attr-defined]
            self._collect()
        self.stream, self.next_ns, self._taken = None, None, 0

    def push(self, stamp_ns: int, pcm: np.ndarray, rate: int) -> None:
        if self.next_ns is not None:
            gap = stamp_ns - self.next_ns
            if gap > self.max_gap_ns or gap < -self.max_gap_ns:
                self._end_stream()
            elif gap > self.jitter_ns:
                self.stream.push(np.zeros(int(gap * rate // S), np.int16), rate)  # type: ignore[attr-defined]
            elif gap < -self.jitter_ns:
                pcm = pcm[int(-gap * rate // S) :]  # the part not fed yet
                stamp_ns = self.next_ns
        if self.stream is None:
            self.stream, self.origin_ns = self.make_stream(), stamp_ns
        if len(pcm):
            self.stream.push(pcm, rate)  # type: ignore[attr-defined]
        self.next_ns = max(self.next_ns or 0, stamp_ns + len(pcm) * S // rate)
        self._collect()
        while self.done and self.done[0][1] < self.next_ns - self.keep_ns:
            self.done.popleft()

    @property
    def open_start_ns(self) -> int | None:
        start = None if self.stream is None else self.stream.open_start  # type: ignore[attr-defined]
        return None if start is None else self._ns(start)

    def segments(self, since_ns: int) -> list[tuple[int, int]]:
        out = [(a, b) for a, b in self.done if b > since_ns]
        current = None if self.stream is None else self.stream.open_segment  # type: ignore[attr-defined]
        if current is not None:
            out.append((self._ns(current[0]), self._ns(current[1])))
        return out


@dataclass
class VoiceState:
    """What the voice thread had found when a window asked: the segments since the asked
    stamp, the onset of the one in progress (None in silence), and the seconds spent scoring
    chunks since the previous request."""

    segments: list[tuple[int, int]]
    open_start_ns: int | None
    busy_s: float


class VoiceThread:
    """The streaming voice activity detector on its own thread, fed every chunk in order.

    ``audio`` queues a chunk (never blocks; nothing is dropped); the thread pushes it into the
    ``VoiceTrack`` and then calls ``forward(stamp_ns, pcm, rate, voiced_from)`` (the
    recogniser's gate) in the same order. ``state(since_ns)`` is answered once every chunk
    queued before it has been scored; ``open_start_ns`` is the onset after the latest scored
    chunk (for readers on other threads). A failure scoring a chunk is logged and counted
    (``errors``); the chunk is then still forwarded, with the onset as it stood.
    """

    def __init__(self, track: VoiceTrack, forward=None):  # noqa: ANN001 - forward: a callable or None
        self.track, self.forward = track, forward
        self.errors = 0
        self.open_start_ns: int | None = None  # onset of the segment in progress after the latest scored chunk
        self._busy_s = 0.0
        self.queue: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._run, name="vad", daemon=True)
        self.thread.start()

    def audio(self, stamp_ns: int, pcm: np.ndarray, rate: int) -> None:
        self.queue.put(("audio", stamp_ns, pcm, rate))

    def state(self, since_ns: int) -> Future:
        """A future of the ``VoiceState`` after every chunk queued so far."""
        future: Future = Future()
        self.queue.put(("state", since_ns, future))
        return future

    def stop(self) -> None:
        self.queue.put(None)

    def _run(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            if item[0] == "state":
                _, since_ns, future = item
                try:
                    state = VoiceState(self.track.segments(since_ns), self.track.open_start_ns, self._busy_s)
                    self._busy_s = 0.0
                    future.set_result(state)
                except Exception as exc:  # a window without voice activity, never a dead thread
                    log.warning("voice activity state failed (%s: %s)", type(exc).__name__, exc)
                    future.set_exception(exc)
                continue
            _, stamp_ns, pcm, rate = item
            t0 = time.perf_counter()
            try:
                self.track.push(stamp_ns, pcm, rate)
            except Exception as exc:  # one chunk unscored, never the later ones
                self.errors += 1
                log.warning("voice activity failed on a chunk (%s: %s)", type(exc).__name__, exc)
            self._busy_s += time.perf_counter() - t0
            self.open_start_ns = onset = self.track.open_start_ns
            if self.forward is not None:
                try:
                    self.forward(stamp_ns, pcm, rate, onset)
                except Exception as exc:
                    log.warning("handing a chunk to the recogniser failed (%s: %s)", type(exc).__name__, exc)


@dataclass
class _Stream:
    stream: object
    start_ns: int
    fed_ns: int  # stamp just past the last fed sample
    voiced_from: int | None = None  # onset of the voiced segment it was opened for (VoiceGate)


class StreamWorker:
    """The recogniser's thread: feeds chunks to a stream, answers 'words up to now' requests.

    A request gets ``(final, partial)``: the words of streams that ended (kept and given
    again until a finishing request takes them; at most ``keep_s`` old) and those of the
    open stream so far.

    Faults cost words, never later utterances: a chunk whose stamp does not follow on from
    the previous chunk (a gap or an overlap of more than a chunk: chunks lost on the way or
    dropped under load, a chunk stamped ahead or behind) is a segment break: the open stream
    is finished (its words are kept) and what the gate kept from before the break is
    forgotten; the next voiced audio opens a new stream (``breaks`` counts them). A
    recogniser error ends the open stream's utterance and drops the stream (``errors``); the
    recogniser replaces a decoder that failed, so the next stream starts afresh.
    """

    def __init__(self, make_stream, gate: EnergyGate | VoiceGate, keep_s: float = 30.0, jitter_s: float = 0.002):
        self.make_stream, self.gate = make_stream, gate
        self.vocabulary: list[str] = []
        self.keep_ns, self.jitter_ns = int(keep_s * S), int(jitter_s * S)
        self.next_ns: int | None = None  # stamp just past the last chunk received
        self.breaks = 0  # discontinuities in the chunk stamps
        self.errors = 0  # recogniser failures
        self.current: _Stream | None = None
        # audio of the open stream not searched yet, in s, as of the last item done (the
        # recogniser holds the first of an utterance until it has its cepstral mean), and the
        # time its search took per second of audio (measured: a running mean)
        self.unsearched_s = 0.0
        self.search_s_per_s = 0.25
        self.chunk_s = 0.0  # length of the latest chunk received
        self.ended: list[tuple[str, int, int]] = []  # words of ended streams not yet taken
        self.noise: np.ndarray | None = None  # non-voiced audio before the stream being opened
        # seconds from the arrival of the chunk that ended a voiced segment to its words, and
        # (stamp_ns just past a finished stream's audio, perf_counter when its words were ready)
        self.latencies: deque[float] = deque(maxlen=200)
        self.finished: deque[tuple[int, float]] = deque(maxlen=200)
        self.queue: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._run, name="asr", daemon=True)
        self.thread.start()

    def audio(self, stamp_ns: int, pcm: np.ndarray, rate: int, voiced_from: int | None = None) -> None:
        """A chunk, with the start (ns) of the voiced segment in progress at it (VoiceGate)."""
        self.chunk_s = len(pcm) / rate
        self.queue.put(("audio", stamp_ns, pcm, rate, voiced_from, time.perf_counter()))

    def request(self, finish: bool, vocabulary: list[str]) -> Future:
        future: Future = Future()
        self.queue.put(("words", finish, vocabulary, future))
        return future

    def stop(self) -> None:
        self.queue.put(None)

    def _run(self) -> None:
        from services.perception.audio.asr import unsearched_s

        while True:
            item = self.queue.get()
            if item is None:
                return
            started = time.perf_counter()
            try:
                if item[0] == "audio":
                    self._audio(item[1], item[2], item[3], item[4], item[5])
                else:
                    self._words(item[1], item[2], item[3])
            except Exception as exc:  # a recogniser failure costs words, never the cycle or later words
                self.errors += 1
                log.warning("speech recognition failed (%s: %s): the utterance is dropped", type(exc).__name__, exc)
                if item[0] == "words" and not item[3].done():
                    item[3].set_exception(exc)
                self._drop()
            held, self.unsearched_s = self.unsearched_s, unsearched_s(self.current.stream) if self.current else 0.0
            if held > 0 and self.unsearched_s == 0:  # this item searched the held audio
                self.search_s_per_s += 0.2 * ((time.perf_counter() - started) / held - self.search_s_per_s)

    def search_eta_s(self) -> float:
        """About how long a request made now would wait, in s: the held audio and the chunks
        queued before it are searched first (at about the rate measured on held searches)."""
        return (self.unsearched_s + self.queue.qsize() * self.chunk_s) * self.search_s_per_s

    def _drop(self) -> None:
        """Drop the open stream after a failure, its utterance ended (its words are lost)."""
        cur, self.current = self.current, None
        if cur is not None:
            try:
                cur.stream.finish()  # type: ignore[attr-defined]
            except Exception as exc:  # the decoder is replaced by the recogniser
                log.debug("ending the failed utterance failed too: %s", exc)

    @staticmethod
    def _timed(cur: _Stream, words) -> list[tuple[str, int, int]]:
        return [(w, cur.start_ns + int(a * S), cur.start_ns + int(b * S)) for w, a, b in words]

    def _end(self, since: float | None = None) -> None:
        """Finish the open stream; its words wait for a request. ``since``: when the chunk
        that ended its segment arrived (perf_counter), for ``latencies``."""
        cur, self.current = self.current, None
        if cur is not None:
            self.ended += self._timed(cur, cur.stream.finish())  # type: ignore[attr-defined]
            self.ended = [w for w in self.ended if w[2] >= cur.fed_ns - self.keep_ns]
            now = time.perf_counter()
            self.finished.append((cur.fed_ns, now))
            if since is not None:
                self.latencies.append(now - since)

    def _audio(
        self, stamp_ns: int, pcm: np.ndarray, rate: int, voiced_from: int | None = None, since: float | None = None
    ) -> None:
        from common.audio import BUS_RATE, resample

        if rate != BUS_RATE:  # the recognisers decode 16 kHz
            pcm, rate = resample(pcm, rate, BUS_RATE), BUS_RATE
        expected, chunk_ns = self.next_ns, len(pcm) * S // rate
        self.next_ns = stamp_ns + chunk_ns
        if expected is not None and abs(stamp_ns - expected) > max(chunk_ns, self.jitter_ns):
            self.breaks += 1
            log.debug("audio stamps jump by %.3f s: segment break", (stamp_ns - expected) / S)
            self._end()
            self.gate.restart()
        cur = self.current
        if cur is not None and not self.gate.keeps(cur.voiced_from, voiced_from):
            self._end(since)  # its voiced segment ended
        cur = self.current
        if cur is None:
            opened = self.gate.push(stamp_ns, pcm, voiced_from)
            if opened is None:
                return
            self.noise = self.gate.noise
            cur = _Stream(self.make_stream(self.vocabulary), opened[0][0], opened[0][0], voiced_from)
            self.current = cur
            chunks = opened
        else:
            self.gate.push(stamp_ns, pcm, voiced_from)
            chunks = [(stamp_ns, pcm)]
        for stamp, samples in chunks:
            end = stamp + len(samples) * S // rate
            if end <= cur.fed_ns:
                continue  # already fed
            gap = int((stamp - cur.fed_ns) * rate // S)
            if gap > 0:
                cur.stream.feed(np.zeros(gap, dtype=np.int16))  # type: ignore[attr-defined]  # a short gap: silence
            elif gap < 0:
                samples = samples[-gap:]  # the part not fed yet
            cur.stream.feed(samples)  # type: ignore[attr-defined]
            cur.fed_ns = end

    def _words(self, finish: bool, vocabulary: list[str], future: Future) -> None:
        self.vocabulary = vocabulary
        partial: list[tuple[str, int, int]] = []
        if finish:
            self._end()
        elif self.current is not None:
            partial = self._timed(self.current, self.current.stream.words())  # type: ignore[attr-defined]
        final = list(self.ended)
        if finish:
            self.ended = []
        future.set_result((final, partial))


class SpeechTracker:
    """Voice activity per window and streaming recognition on a worker thread (see module doc)."""

    def __init__(self, settings: SpeechSettings | None = None):
        self.settings = settings or SpeechSettings()
        self.buffer = AudioBuffer(self.settings.buffer_s)
        self._vad = None
        self._asr = None
        self._disabled_reason: str | None = None if self.settings.enabled else "disabled in config"
        self._open_start_ns: int | None = None
        self._voice: VoiceThread | None = None  # the streaming VAD on its thread (backends that stream)
        self._worker: StreamWorker | None = None
        self._reported_until_ns = 0  # words ending before this were reported
        self._held: list[tuple[str, int, int]] = []  # finished words not yet reported (they end after a window)
        self._vocabulary: list[str] = self._words_for([])
        self._scene_labels: list[str] = []  # the latest scene's own words (close_window's vocabulary)
        self._late: list[Future] = []  # finishing requests that timed out; their words are kept

    def _load(self) -> bool:
        if self._disabled_reason is not None:
            return False
        if self._vad is None:
            try:
                self._vad = self._make_vad()
                self._asr = self._make_recognizer()
                if self._vad.streams:
                    track = VoiceTrack(self._vad.stream, keep_s=self.settings.buffer_s)
                    self._voice = VoiceThread(track, self._to_recogniser if self._asr is not None else None)
            except Exception as exc:  # a missing audio stack disables speech, never the cycle
                self._disabled_reason = f"{type(exc).__name__}: {exc}"
                log.warning("speech is off: %s", self._disabled_reason)
                return False
        return True

    def _make_vad(self):
        from services.perception.audio import VoiceActivityDetector

        try:
            return VoiceActivityDetector(self.settings.vad)
        except MissingDependency as exc:  # the silero model's packages are missing: webrtc still works
            if self.settings.vad != "silero":
                raise
            log.warning("silero voice activity is unavailable (%s); using webrtc", exc)
            return VoiceActivityDetector("webrtc")

    def _make_recognizer(self):
        if self.settings.asr == "none":
            return None
        from services.perception.audio import make_recognizer

        kwargs: dict[str, object] = {"model_dir": self.settings.asr_model} if self.settings.asr_model else {}
        if self.settings.asr == "pocketsphinx":
            kwargs["own_process"] = self.settings.asr_process
        return make_recognizer(self.settings.asr, **kwargs)

    def _words_for(self, scene_vocabulary: list[str]) -> list[str]:
        """The recogniser's vocabulary: configured + the scene's words (+ everyday objects with the scene LM)."""
        from services.perception.audio.asr import HOUSEHOLD_OBJECTS

        extra = list(HOUSEHOLD_OBJECTS) if self.settings.language_model != "general" else []
        return sorted({*self.settings.vocabulary, *scene_vocabulary, *extra})

    def _stream(self, vocabulary: list[str]):
        from services.perception.audio.asr import SCENE_COMMON_WORDS, open_stream, words_of

        noise = self._worker.noise if self._worker is not None and self.settings.denoise else None
        # scene words that may replace the general model's: the configured ones, this scene's
        # and the colours, sizes and tabletop things of any scene; everyday object names and
        # the setting's other common words only favour (they are common English words, and put
        # in for the general model's they cost more than they bring)
        scene = {*words_of([*self.settings.vocabulary, *self._scene_labels]), *SCENE_COMMON_WORDS}
        return open_stream(
            self._asr,
            vocabulary or None,
            self.settings.language_model,
            noise,
            self.settings.denoise_floor,
            self.settings.scene_word_posterior,
            scene,
        )

    @property
    def active(self) -> bool:
        return self._load()

    def heard_to(self, end_ns: int) -> bool:
        """Whether the audio up to ``end_ns`` is in, or none is coming: no audio yet, or the
        latest more than ``AUDIO_GONE_S`` before it."""
        until = self.buffer.heard_until_ns()
        return until is None or until >= end_ns or until < end_ns - int(AUDIO_GONE_S * S)

    def warm_up(self) -> None:
        """Load the voice activity detector and the recogniser (and its first scene LM) now."""
        if self._load() and self._asr is not None:
            stream = self._stream(self._vocabulary)
            stream.feed(np.zeros(1600, dtype=np.int16))
            stream.finish()

    def add(self, chunk: AudioChunk) -> None:
        """Queue a chunk: scored by the voice thread (streaming backends), which hands it on to
        the recogniser's thread, or straight to the recogniser's gate (webrtc)."""
        if not self.buffer.add(chunk) or not self._load():
            return
        pcm = np.frombuffer(chunk.data, dtype="<i2").astype(np.int16)
        if self._voice is not None:
            self._voice.audio(chunk.stamp_ns, pcm, chunk.sample_rate)
        elif self._asr is not None:
            self._to_recogniser(chunk.stamp_ns, pcm, chunk.sample_rate, None)

    def _to_recogniser(self, stamp_ns: int, pcm: np.ndarray, rate: int, voiced_from: int | None) -> None:
        """A chunk for the recogniser's gate, with the onset of the voiced segment in progress
        at it (VoiceGate) or None (EnergyGate); the worker starts with the first chunk."""
        if self._worker is None:
            chunk_s = max(len(pcm), 1) / rate
            if self._voice is not None:
                gate: EnergyGate | VoiceGate = VoiceGate(
                    self.settings.pre_roll_s, keep=int(np.ceil(max(self.settings.pre_roll_s, 1.0) / chunk_s))
                )
            else:
                pre = int(np.ceil(max(self.settings.pre_roll_s, 0.3) / chunk_s))
                gate = EnergyGate(self.settings.gate_db, keep=int(15.0 / chunk_s), pre_roll=pre)
            worker = StreamWorker(self._stream, gate)
            worker.vocabulary = self._vocabulary
            self._worker = worker
        self._worker.audio(stamp_ns, pcm, rate, voiced_from)

    def close_window(self, start_ns: int, end_ns: int, mouths: MouthSeries, vocabulary: list[str]) -> SpeechResult:
        """Voice activity of [start_ns, end_ns) and the words recognised in it (see module doc)."""
        result = SpeechResult()
        if not self._load() or self.buffer.sample_rate is None:
            return result
        if self._voice is not None:  # scored as the chunks came, on the voice thread
            t0 = time.perf_counter()
            since_ns = start_ns - int(self.settings.max_utterance_s * S)
            try:
                state = self._voice.state(since_ns).result(timeout=VOICE_WAIT_S)
            except Exception as exc:  # behind by more than VOICE_WAIT_S of scoring, or failed
                log.warning("voice activity not ready for the window (%s): no voice in it", type(exc).__name__)
                state = VoiceState([], None, 0.0)
            result.timings_ms["vad"] = state.busy_s * 1e3
            result.timings_ms["vad_wait"] = (time.perf_counter() - t0) * 1e3
            segments = state.segments
            onset = state.open_start_ns
            ongoing = [onset] if onset is not None and end_ns - onset < self.settings.max_utterance_s * S else []
        else:
            t0 = time.perf_counter()
            sr = self.buffer.sample_rate
            buf_start = min(start_ns, self._open_start_ns) if self._open_start_ns is not None else start_ns
            pcm = self.buffer.between(buf_start, end_ns)
            segments = [(buf_start + int(a * 1e9), buf_start + int(b * 1e9)) for a, b in self._vad.segments(pcm, sr)]
            result.timings_ms["vad"] = (time.perf_counter() - t0) * 1e3
            hang = int(self.settings.hangover_s * 1e9)
            ongoing = [
                a for a, b in segments if b >= end_ns - hang and (end_ns - a) < self.settings.max_utterance_s * 1e9
            ]
            self._open_start_ns = ongoing[0] if ongoing else None
        result.voiced = [(max(a, start_ns), min(b, end_ns)) for a, b in segments if b > start_ns and a < end_ns]
        result.speaker = choose_speaker(mouths, result.voiced) if result.voiced else None
        self._vocabulary = self._words_for(vocabulary)
        self._scene_labels = list(vocabulary)
        t1 = time.perf_counter()
        words, late = self._recognised(finish=not ongoing, wait_s=self.settings.asr_wait_s)
        result.timings_ms["asr_wait"] = (time.perf_counter() - t1) * 1e3
        result.texts = self._attribute(words, late, segments, start_ns, end_ns, mouths, final=not ongoing)
        return result

    def _recognised(
        self, finish: bool, wait_s: float
    ) -> tuple[list[tuple[str, int, int, str]], list[tuple[str, int, int]]]:
        """(words as (word, start_ns, end_ns, kind), words of finished streams that came too
        late for an earlier window), waiting at most ``wait_s``. Kinds: "held" (kept here from
        an earlier window), "final" (of ended streams; the worker gives them again until a
        finishing request takes them), "partial" (of the open stream; may still change)."""
        late_words: list[tuple[str, int, int]] = []
        held = [(w, a, b, "held") for w, a, b in self._held]
        if self._worker is None:
            return held, late_words
        if self._worker.search_eta_s() > wait_s:
            # the open stream's first audio (or a backlog of chunks) is still to be searched:
            # its words or its finish cannot come within the wait; they come with a later window
            wait_s = 0.0
        future = self._worker.request(finish, self._vocabulary)
        try:
            final, partial = future.result(timeout=wait_s)
        except TimeoutError:
            log.debug("recogniser %.0f ms behind: this window's words come with a later scene", wait_s * 1e3)
            if finish:
                self._late.append(future)
            final, partial = [], []
        except Exception:  # logged by the worker
            final, partial = [], []
        for late in [f for f in self._late if f is not future and f.done()]:
            self._late.remove(late)
            if late.exception() is None:
                late_words += late.result()[0]
        return held + [(*w, "final") for w in final] + [(*w, "partial") for w in partial], late_words

    def _attribute(self, words, late, segments, start_ns: int, end_ns: int, mouths: MouthSeries, final: bool):
        """(text, speaker, start_ns) per voiced segment of the words said in this window
        (``words`` from ``_recognised``; ``late``: words of an earlier window whose recognition
        finished only now; ``final``: the worker's ended streams were taken by this request)."""
        pad = int(0.2 * S)
        guard = end_ns - int(self.settings.word_guard_s * S)
        partial = [i for i, (*_, kind) in enumerate(words) if kind == "partial"]
        hold = self.settings.partial_hold_words
        recent = end_ns - int(self.settings.partial_hold_s * S)
        # the open stream's newest words, just ended at the window's end, may still change
        unstable = {i for i in (partial[-hold:] if hold else []) if words[i][2] > recent}
        said, held = [], []
        for i, (w, a, b, kind) in enumerate(words):
            if i in unstable:
                continue  # asked for again at the next window (as partial or final words)
            if (a + b) // 2 <= self._reported_until_ns:
                continue  # reported in an earlier window (a final hypothesis may move its end a little)
            if b > (guard if kind == "partial" else end_ns):
                if kind == "held" or (kind == "final" and final):
                    held.append((w, a, b))  # a finished stream's later words wait for their window
                continue
            mid = (a + b) // 2
            seg = next((sg for sg in segments if sg[0] - pad <= mid <= sg[1] + pad), None)
            if seg is not None:
                said.append((w, a, b, seg))
        late_said = [(w, a, b, (a, b)) for w, a, b in late if (a + b) // 2 > self._reported_until_ns]
        if late_said:  # one segment for the late words of each earlier stream
            first, last = min(a for _, a, _, _ in late_said), max(b for _, _, b, _ in late_said)
            late_said = [(w, a, b, (first, last)) for w, a, b, _ in late_said]
        said = late_said + said
        self._held = held
        if said:
            self._reported_until_ns = max(self._reported_until_ns, max(b for _, _, b, _ in said))
        texts: list[tuple[str, str | None, int]] = []
        for seg in dict.fromkeys(sg for *_, sg in said):
            part = [w for w, _, _, sg in said if sg == seg]
            texts.append((" ".join(part), choose_speaker(mouths, [seg]), seg[0]))
        return texts

    def close(self) -> None:
        if self._voice is not None:
            self._voice.stop()
            self._voice.thread.join(timeout=VOICE_WAIT_S)
            self._voice = None
        if self._worker is not None:
            self._worker.stop()
            self._worker = None


@dataclass
class Transcription:
    """What ``transcribe_recording`` heard: voiced segments and transcripts (times in s from
    the recording's start), and the recogniser's end-of-segment latencies (s)."""

    segments: list[tuple[float, float]]
    texts: list[tuple[str, float]]  # (text, start_s) per voiced segment, in order
    latencies_s: list[float]
    ready_s: list[float]  # with ``pace``: when each stream's words were ready, in recording time (s)

    @property
    def transcript(self) -> str:
        return " ".join(text for text, _ in self.texts)


def transcribe_recording(
    pcm: np.ndarray,
    rate: int,
    settings: SpeechSettings | None = None,
    vocabulary: list[str] | None = None,
    chunk_s: float = 0.04,
    cycle_s: float = 1.5,
    recognizer=None,
    pace: float = 0.0,
) -> Transcription:
    """A recording through the service's own speech path: ``chunk_s`` chunks into a
    SpeechTracker (voice activity, the voice gate, noise suppression, the streaming
    recogniser and its language models), a window closed every ``cycle_s`` with
    ``vocabulary`` as the scene's words, then 0.6 s of silence so the last segment ends.
    Each window waits for the recogniser (unless ``settings`` say otherwise); ``pace`` > 0
    feeds the chunks at that multiple of real time (1: as a microphone would).
    ``recognizer``: an already loaded one to use (tests and benchmarks share one)."""
    from common.audio import BUS_RATE, resample

    settings = settings or SpeechSettings(asr_wait_s=30.0)
    if vocabulary:  # known from the start, so the first stream already favours it
        settings = settings.model_copy(update={"vocabulary": [*settings.vocabulary, *vocabulary]})
    x = np.asarray(pcm, dtype=np.int16)
    if rate != BUS_RATE:
        x, rate = resample(x, rate, BUS_RATE), BUS_RATE
    x = np.concatenate([x, np.zeros(int(0.6 * rate), np.int16)])
    tracker = SpeechTracker(settings)
    if recognizer is not None:
        tracker._make_recognizer = lambda: recognizer
    chunk = max(int(chunk_s * rate), 1)
    n_windows = int(np.ceil(len(x) / rate / cycle_s))
    voiced: list[list[int]] = []
    texts: list[tuple[str, float]] = []
    i, t0 = 0, time.perf_counter()
    try:
        for w in range(n_windows):
            start, end = int(w * cycle_s * S), int((w + 1) * cycle_s * S)
            while i * chunk < len(x) and i * chunk * S // rate < end:
                stamp = i * chunk * S // rate
                if pace > 0:
                    time.sleep(max(0.0, t0 + stamp / S / pace - time.perf_counter()))
                data = x[i * chunk : (i + 1) * chunk].tobytes()
                tracker.add(AudioChunk(index=i, stamp_ns=stamp, sample_rate=rate, data=data))
                i += 1
            result = tracker.close_window(start, end, {}, list(vocabulary or []))
            for a, b in result.voiced:
                if voiced and a <= voiced[-1][1] + S // 100:
                    voiced[-1][1] = max(voiced[-1][1], b)
                else:
                    voiced.append([a, b])
            texts += [(text, start_ns / S) for text, _, start_ns in result.texts if text]
        worker = tracker._worker
        latencies = list(worker.latencies) if worker is not None else []
        ready = [(at - t0) * pace for _, at in worker.finished] if worker is not None and pace > 0 else []
    finally:
        if tracker._worker is not None:  # end an open stream: a shared recogniser must be free for the next
            tracker._worker.request(True, []).result(timeout=60.0)
        tracker.close()
    duration = (len(x) - int(0.6 * rate)) / rate
    segments = [(round(a / S, 3), round(min(b / S, duration), 3)) for a, b in voiced if a / S < duration]
    return Transcription(segments, texts, latencies, ready)
