"""Voice activity on real recordings (tests/data/speech): Silero finds read speech in white
and pink noise at 10 and 5 dB SNR, with onsets near the reference alignments, and stays
quiet on noise alone and on real non-speech sound; recognition is gated by it, so noise
alone never reaches the recogniser and yields no words."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from common.audio import read_wav
from common.errors import ConfigError, MissingDependency
from common.messages import AudioChunk
from services.perception.audio import VAD_BACKENDS, VoiceActivityDetector
from services.perception.speech import SpeechSettings, SpeechTracker

DATA = Path(__file__).resolve().parents[1] / "data" / "speech"
RATE = 16000
S = 1_000_000_000
T0 = 5 * S
LEAD_S, TAIL_S = 0.8, 0.8
META = json.loads((DATA / "transcripts.json").read_text())
SPEECH = [name for name, m in META.items() if m["speech_s"]]
SOUNDS = [name for name, m in META.items() if not m["speech_s"]]


def recording(name: str) -> np.ndarray:
    pcm, rate = read_wav(DATA / name)
    assert rate == RATE
    return pcm


def noise(kind: str, n: int, seed: int) -> np.ndarray:
    """Unit-RMS white, pink (1/f power) or brown (1/f²) noise."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1 / RATE)
    f[0] = f[1]
    power = {"white": 0.0, "pink": 1.0, "brown": 2.0}[kind]
    y = np.fft.irfft(np.fft.rfft(rng.normal(0, 1, n)) / f ** (power / 2), n)
    return y / np.std(y)


def in_noise(
    name: str, kind: str, snr_db: float, seed: int, lead_s: float = LEAD_S, tail_s: float = TAIL_S
) -> tuple[np.ndarray, tuple[float, float]]:
    """The recording with ``lead_s``/``tail_s`` of silence around it, in noise at ``snr_db``
    below the power of its speech (over the reference span); the speech span in it (s)."""
    start, end = META[name]["speech_s"]
    x = np.concatenate([np.zeros(int(lead_s * RATE)), recording(name).astype(np.float64), np.zeros(int(tail_s * RATE))])
    voiced = x[int((start + lead_s) * RATE) : int((end + lead_s) * RATE)]
    n = noise(kind, len(x), seed) * np.sqrt(np.mean(voiced**2) / 10 ** (snr_db / 10))
    return np.clip(np.round(x + n), -32768, 32767).astype(np.int16), (start + lead_s, end + lead_s)


def level(kind: str, seconds: float, dbfs: float, seed: int) -> np.ndarray:
    y = noise(kind, int(seconds * RATE), seed) * 10 ** (dbfs / 20) * 32768
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


@pytest.fixture(scope="module")
def silero() -> VoiceActivityDetector:
    return VoiceActivityDetector("silero")


@pytest.fixture(scope="module")
def recognizer():
    """One pocketsphinx recogniser for the trackers of this module (it caches its decoders)."""
    from services.perception.audio import make_recognizer

    return make_recognizer("pocketsphinx")


def test_silero_is_the_default_and_webrtc_stays_an_option(silero) -> None:
    assert set(VAD_BACKENDS) >= {"silero", "webrtc"}
    assert VoiceActivityDetector().backend == "silero" and SpeechSettings().vad == "silero"
    assert silero.streams and not VoiceActivityDetector("webrtc").streams
    with pytest.raises(ConfigError):
        VoiceActivityDetector("webrtc").stream()


def test_the_model_loads_on_first_use_not_at_import() -> None:
    code = (
        "import sys; import services.perception.audio, services.perception.speech; "
        "print(sorted(m for m in ('onnxruntime', 'silero_vad', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=DATA.parents[2])
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.parametrize("snr_db", [10.0, 5.0])
@pytest.mark.parametrize("kind", ["white", "pink"])
def test_speech_is_found_in_broadband_noise_near_its_onset(silero, kind: str, snr_db: float) -> None:
    """Ten noise draws, over the five recordings: speech found in at least nine, and where it
    is found, the first segment starts within 100 ms of the first word (150 ms at 5 dB)."""
    found, errors = 0, []
    for seed in range(10):
        x, (start, end) = in_noise(SPEECH[seed % len(SPEECH)], kind, snr_db, seed)
        hits = [(a, b) for a, b in silero.segments(x, RATE) if b > start and a < end]
        found += bool(hits)
        if hits:
            errors.append(hits[0][0] - start)
    assert found >= 9, (kind, snr_db, found)
    assert max(abs(e) for e in errors) <= (0.1 if snr_db >= 10 else 0.15), errors


def test_clean_recordings_give_one_segment_around_the_words(silero) -> None:
    for name in SPEECH:
        start, end = META[name]["speech_s"]
        segments = silero.segments(recording(name), RATE)
        assert len(segments) == 1, (name, segments)
        (a, b) = segments[0]
        assert a <= start + 0.1 and b >= end - 0.1 and b <= end + 0.5, (name, segments, (start, end))


@pytest.mark.parametrize("kind", ["white", "pink", "brown"])
def test_no_speech_in_noise_alone(silero, kind: str) -> None:
    for dbfs in (-60.0, -40.0, -25.0, -12.0, -3.0):
        for seed in range(3):
            assert silero.segments(level(kind, 2.0, dbfs, seed), RATE) == [], (kind, dbfs, seed)


def test_no_speech_in_real_non_speech_sounds(silero) -> None:
    """A bell, a chime and crumpling paper (CC-BY recordings), as they are and 10 dB louder
    (clipped), alone and over faint room noise."""
    for name in SOUNDS:
        sound = recording(name).astype(np.float64)
        for gain in (1.0, 3.16):
            for floor in (None, -50.0):
                x = np.concatenate([np.zeros(RATE // 2), sound * gain, np.zeros(RATE // 2)])
                if floor is not None:
                    x = x + level("pink", len(x) / RATE, floor, seed=1)
                pcm = np.clip(np.round(x), -32768, 32767).astype(np.int16)
                assert silero.segments(pcm, RATE) == [], (name, gain, floor)


@pytest.mark.parametrize("chunk_ms", [20, 40, 100])
def test_streaming_in_chunks_gives_the_whole_buffer_segments(silero, chunk_ms: int) -> None:
    x, _ = in_noise("librivox-0890.wav", "pink", 10.0, seed=4)
    whole = silero.segments(x, RATE)
    stream = silero.stream()
    step = RATE * chunk_ms // 1000
    for i in range(0, len(x), step):
        stream.push(x[i : i + step], RATE)
    assert stream.close() == whole and whole


def test_stream_reports_the_segment_in_progress(silero) -> None:
    x, (start, _) = in_noise("goforward.wav", "white", 10.0, seed=2)
    stream = silero.stream()
    stream.push(x[: int((start - 0.3) * RATE)])
    assert stream.open_start is None and stream.open_segment is None
    stream.push(x[int((start - 0.3) * RATE) : int((start + 0.5) * RATE)])
    assert stream.open_start is not None and abs(stream.open_start - start) <= 0.1
    assert stream.open_segment is not None and stream.segments == []


def test_silero_options_are_checked() -> None:
    with pytest.raises(ConfigError):
        VoiceActivityDetector("silero", threshold=1.5)
    with pytest.raises(ConfigError, match="no model"):
        VoiceActivityDetector("silero", model="missing.onnx")


# ----------------------------------------------------------------------- recognition gated by voice


class Recording:
    """Wraps the tracker's recognition streams: counts streams and samples fed to them."""

    def __init__(self, tracker: SpeechTracker):
        self.streams, self.samples = 0, 0
        make = tracker._stream

        def stream(vocabulary):
            self.streams += 1
            inner = make(vocabulary)
            outer = self

            class Fed:
                def feed(self, pcm):
                    outer.samples += len(pcm)
                    inner.feed(pcm)

                def __getattr__(self, name):
                    return getattr(inner, name)

            return Fed()

        tracker._stream = stream


def listen(
    audio: np.ndarray, recognizer, cycle_s: float = 1.5, chunk_ms: int = 40, **settings
) -> tuple[list[str], int, Recording]:
    """Feed ``audio`` in chunks and close a window every ``cycle_s``: the transcripts, the
    number of voiced intervals and what the recogniser was fed."""
    tracker = SpeechTracker(SpeechSettings(asr_wait_s=10.0, **settings))
    tracker._make_recognizer = lambda: recognizer
    assert tracker.active
    fed = Recording(tracker)
    chunk = RATE * chunk_ms // 1000
    texts, voiced, i = [], 0, 0
    try:
        for w in range(int(np.ceil(len(audio) / RATE / cycle_s))):
            start, end = T0 + int(w * cycle_s * S), T0 + int((w + 1) * cycle_s * S)
            while i * chunk < len(audio) and T0 + i * chunk * S // RATE < end:
                data = audio[i * chunk : (i + 1) * chunk].tobytes()
                tracker.add(AudioChunk(index=i, stamp_ns=T0 + i * chunk * S // RATE, sample_rate=RATE, data=data))
                i += 1
            result = tracker.close_window(start, end, {}, ["red cup"])
            texts += [text for text, _, _ in result.texts]
            voiced += len(result.voiced)
    finally:
        if tracker._worker is not None:  # end an open stream: the next tracker shares the recogniser
            tracker._worker.request(True, []).result(timeout=30.0)
        tracker.close()
    return texts, voiced, fed


@pytest.mark.parametrize("kind", ["white", "pink", "brown"])
def test_noise_alone_never_reaches_the_recogniser(recognizer, kind: str) -> None:
    """Noise that steps up from -45 to -20 and -6 dBFS, 2 s at each level."""
    x = np.concatenate([level(kind, 2.0, dbfs, seed) for seed, dbfs in enumerate((-45.0, -20.0, -6.0))])
    texts, voiced, fed = listen(x, recognizer)
    assert texts == [] and voiced == 0 and fed.streams == 0, (kind, texts, voiced)


def test_non_speech_sounds_never_reach_the_recogniser(recognizer) -> None:
    parts = [level("pink", 0.6, -50.0, seed=5)]
    for name in SOUNDS:
        parts += [recording(name), level("pink", 0.6, -50.0, seed=len(parts))]
    texts, voiced, fed = listen(np.concatenate(parts), recognizer)
    assert texts == [] and voiced == 0 and fed.streams == 0


def test_the_recogniser_hears_only_the_voiced_audio(recognizer) -> None:
    """Speech at 10 dB SNR with 1.5 s of noise before and after it: one stream, fed the voiced
    segment with its pre-roll (0.15 s) and closing silence (0.25 s), not the noise around it;
    its words come out in the windows."""
    x, (start, end) = in_noise("goforward.wav", "pink", 10.0, seed=3, lead_s=1.5, tail_s=1.5)
    texts, voiced, fed = listen(x, recognizer)
    fed_s = fed.samples / RATE
    assert fed.streams == 1 and voiced >= 1
    assert end - start < fed_s <= (end - start) + 0.15 + 0.25 + 2 * 0.03 + 0.2, fed_s  # + padding, 2 frames
    assert fed_s < 0.5 * len(x) / RATE
    assert texts, texts


def test_clean_speech_is_recognised_through_the_gate(recognizer) -> None:
    x, _ = in_noise("goforward.wav", "pink", 30.0, seed=1)
    texts, _, fed = listen(x, recognizer, language_model="general")
    words = " ".join(texts).split()
    assert {"forward", "ten"} <= set(words), words
    assert fed.streams == 1


def test_tracker_falls_back_to_webrtc_without_the_silero_model(monkeypatch) -> None:
    import services.perception.audio.vad as vad

    def missing(name: str = "silero_vad.onnx"):
        raise MissingDependency("'silero_vad' is not installed")

    monkeypatch.setattr(vad, "silero_model_path", missing)
    tracker = SpeechTracker(SpeechSettings(asr="none"))
    assert tracker.active and tracker._vad.backend == "webrtc" and tracker._voice is None


def test_voice_activity_is_scored_off_the_callers_thread_with_the_same_segments(silero) -> None:
    """The tracker's ``add`` only queues a chunk: Silero scores it on the voice thread, and
    each window gets the segments a VAD stream fed on the caller's thread gives at the same
    point of the audio (no chunk lost, nothing detected differently), speech and silence both."""
    import threading

    from services.perception.speech import VoiceTrack

    x, _ = in_noise("librivox-0890.wav", "pink", 10.0, seed=6, lead_s=1.0, tail_s=2.0)
    scored_on: set[str] = set()

    def stream():
        inner = silero.stream()

        class Watched:
            def push(self, pcm, rate=RATE):  # noqa: ANN001
                scored_on.add(threading.current_thread().name)
                inner.push(pcm, rate)

            def __getattr__(self, name):  # noqa: ANN001
                return getattr(inner, name)

        return Watched()

    tracker = SpeechTracker(SpeechSettings(asr="none"))
    tracker._make_vad = lambda: SimpleNamespace(streams=True, stream=stream, backend="silero")
    assert tracker.active
    reference = VoiceTrack(silero.stream, keep_s=tracker.settings.buffer_s)
    chunk, cycle_s, i, windows = RATE * 40 // 1000, 1.0, 0, []
    try:
        for w in range(int(np.ceil(len(x) / RATE / cycle_s))):
            start, end = T0 + int(w * cycle_s * S), T0 + int((w + 1) * cycle_s * S)
            while i * chunk < len(x) and T0 + i * chunk * S // RATE < end:
                stamp = T0 + i * chunk * S // RATE
                pcm = x[i * chunk : (i + 1) * chunk]
                tracker.add(AudioChunk(index=i, stamp_ns=stamp, sample_rate=RATE, data=pcm.tobytes()))
                reference.push(stamp, pcm, RATE)
                i += 1
            result = tracker.close_window(start, end, {}, [])
            since = start - int(tracker.settings.max_utterance_s * S)
            expected = [(max(a, start), min(b, end)) for a, b in reference.segments(since) if b > start and a < end]
            windows.append((result.voiced, expected))
    finally:
        tracker.close()
    assert all(got == want for got, want in windows), windows
    assert any(want for _, want in windows) and any(not want for _, want in windows), windows
    assert scored_on == {"vad"}, scored_on
