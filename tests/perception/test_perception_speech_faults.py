"""Speech recognition survives faults (real recordings, the service's own speech path): a
decoder that fails once, and chunk stamps that jump (a gap, an overlap, a chunk stamped
ahead), cost the words of that moment and never those of later utterances."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from common.audio import read_wav
from common.messages import AudioChunk
from services.perception.speech import SpeechSettings, SpeechTracker

S = 1_000_000_000
RATE = 16000
CHUNK = 640  # 40 ms, as capture sends them
T0 = 5 * S
CARDS = Path(__file__).parents[1] / "data" / "speech" / "cards-005.wav"  # eight of spades four of clubs seven of hearts
SCENE = ["spades", "clubs", "hearts"]


@pytest.fixture(scope="module")
def cards() -> np.ndarray:
    pcm, rate = read_wav(CARDS)
    assert rate == RATE
    return pcm


def room(seconds: float, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 30.0, int(seconds * RATE)).astype(np.int16)


def said(tracker: SpeechTracker, audio: np.ndarray, fault=None, cycle_s: float = 1.5) -> list[tuple[int, str]]:
    """Feed ``audio`` as 40 ms chunks, closing a window every ``cycle_s``; ``fault(i, chunk)``
    gives the chunks to send in place of chunk ``i``. (window end ns, transcript) per window."""
    out, w, cycle = [], 0, int(cycle_s * S)
    for i in range(len(audio) // CHUNK):
        stamp = T0 + i * CHUNK * S // RATE
        chunk = AudioChunk(index=i, stamp_ns=stamp, sample_rate=RATE, data=audio[i * CHUNK : (i + 1) * CHUNK].tobytes())
        for c in fault(i, chunk) if fault is not None else [chunk]:
            tracker.add(c)
        if stamp + CHUNK * S // RATE >= T0 + (w + 1) * cycle:
            result = tracker.close_window(T0 + w * cycle, T0 + (w + 1) * cycle, {}, [])
            out.append((T0 + (w + 1) * cycle, " ".join(text for text, _, _ in result.texts)))
            w += 1
    return out


def heard(windows: list[tuple[int, str]], after_ns: int = 0) -> Counter[str]:
    """How often each scene word was heard in the windows that end after ``after_ns``."""
    return Counter(word for end, text in windows if end > after_ns for word in text.split() if word in SCENE)


@pytest.fixture(scope="module")
def recognizer():
    from services.perception.audio.asr import PocketSphinxRecognizer

    return PocketSphinxRecognizer()


def tracker_on(recognizer) -> SpeechTracker:
    """A SpeechTracker on a shared recogniser, warmed up as the service does."""
    tracker = SpeechTracker(SpeechSettings(asr_wait_s=30.0, vocabulary=SCENE))
    tracker._make_recognizer = lambda: recognizer
    tracker.warm_up()
    return tracker


def test_a_decoder_that_fails_once_leaves_later_utterances_recognised(monkeypatch, cards) -> None:
    """process_raw raises once, mid-utterance: that utterance's words are lost, the next
    utterances are recognised (the failed decoder's utterance was ended and it was replaced)."""
    from services.perception.audio import asr

    class Flaky:
        """A real decoder whose process_raw raises once, on the call ``fail_at`` of all decoders."""

        calls = 0
        fail_at = 40  # a second or so into the first utterance

        def __init__(self, decoder):
            self._decoder = decoder

        def process_raw(self, *args, **kwargs):
            Flaky.calls += 1
            if Flaky.calls == Flaky.fail_at:
                raise RuntimeError("Failed to process audio")
            return self._decoder.process_raw(*args, **kwargs)

        def __getattr__(self, name):
            return getattr(self._decoder, name)

    real = asr.PocketSphinxRecognizer._new_decoder
    monkeypatch.setattr(asr.PocketSphinxRecognizer, "_new_decoder", lambda self, **f: Flaky(real(self, **f)))
    tracker = SpeechTracker(SpeechSettings(asr_wait_s=30.0, vocabulary=SCENE))
    tracker.warm_up()
    Flaky.calls = 0
    audio = np.concatenate([room(1.0, 1), cards, room(1.0, 2), cards, room(1.0, 3), cards, room(1.0, 4)])
    try:
        windows = said(tracker, audio)
        assert Flaky.calls >= Flaky.fail_at  # it did fail
        errors = getattr(tracker._worker, "errors", None)
    finally:
        tracker.close()
    # the first sentence is lost (at most a word or two of it heard); the next two are heard whole
    assert all(n >= 2 for n in heard(windows).values()) and len(heard(windows)) == 3, windows
    assert errors == 1  # one failure, counted; none after it


@pytest.mark.parametrize("kind", ["ahead", "gap", "overlap"])
def test_a_jump_in_the_chunk_stamps_is_a_segment_break(recognizer, cards, kind: str) -> None:
    """After a first sentence, a chunk stamped 1 s ahead, 10 chunks lost, or a chunk
    overlapping the one before, just before the speaker starts again: the stream breaks
    there and the second sentence is heard whole."""
    second = int((2.0 + len(cards) / RATE) * RATE)  # samples before the second sentence
    onset = second // CHUNK
    at = onset - 5 if kind != "gap" else onset - 12

    def fault(i: int, chunk: AudioChunk) -> list[AudioChunk]:
        if kind == "ahead" and i == at:
            return [chunk.model_copy(update={"stamp_ns": chunk.stamp_ns + S}), chunk]
        if kind == "gap" and at <= i < at + 10:
            return []
        if kind == "overlap" and i == at:
            return [chunk.model_copy(update={"stamp_ns": chunk.stamp_ns - 3 * CHUNK * S // RATE // 2})]
        return [chunk]

    tracker = tracker_on(recognizer)
    audio = np.concatenate([room(1.0, 1), cards, room(1.0, 2), cards, room(0.8, 3)])
    try:
        windows = said(tracker, audio, fault)
        breaks = getattr(tracker._worker, "breaks", None)
    finally:
        if tracker._worker is not None:  # the shared recogniser is free for the next test
            tracker._worker.request(True, []).result(timeout=60.0)
        tracker.close()
    # the first sentence starts the recogniser (its first words may be wrong); the second is heard whole
    assert heard(windows, T0 + onset * CHUNK * S // RATE) == {"spades": 1, "clubs": 1, "hearts": 1}, windows
    assert breaks is not None and breaks >= 1


def test_a_stray_chunk_at_another_rate_does_not_lock_the_stream(recognizer, cards) -> None:
    """The stream's first chunks are an empty one at 1 Hz and one at 192 kHz (schema-valid, from
    anywhere on the bus); the microphone's 16 kHz audio that follows takes the stream over within
    a second: its first sentence starts the recogniser (as in the test above), the second is
    heard whole."""

    def fault(i: int, chunk: AudioChunk) -> list[AudioChunk]:
        if i == 0:
            stray = AudioChunk(index=0, stamp_ns=chunk.stamp_ns, sample_rate=192_000, data=b"\x00\x80" * 4096)
            return [AudioChunk(index=0, stamp_ns=chunk.stamp_ns, sample_rate=1, data=b""), stray, chunk]
        return [chunk]

    second = int((3.0 + len(cards) / RATE) * RATE)  # samples before the second sentence
    tracker = tracker_on(recognizer)
    audio = np.concatenate([room(2.0, 1), cards, room(1.0, 2), cards, room(0.8, 3)])
    try:
        windows = said(tracker, audio, fault)
        rate = tracker.buffer.sample_rate
    finally:
        if tracker._worker is not None:
            tracker._worker.request(True, []).result(timeout=60.0)
        tracker.close()
    assert rate == RATE
    assert heard(windows, T0 + second * S // RATE) == {"spades": 1, "clubs": 1, "hearts": 1}, windows


@pytest.mark.parametrize("name", ["cards-005.wav", "librivox-0880.wav"])
def test_the_first_utterance_after_start_is_heard_as_well_as_a_later_one(recognizer, name: str) -> None:
    """A fresh tracker hears its first sentence about as well as the same sentence said again:
    the words of the search on the decoder's own cepstral mean, before the stream has estimated
    its own, are never reported (they were wrong in half the first utterances, e.g. 'horrific
    close seven of hearts')."""
    from services.perception.audio.bench import pooled_wer

    pcm, rate = read_wav(CARDS.with_name(name))
    assert rate == RATE
    text = json.loads((CARDS.with_name("transcripts.json")).read_text())[name]["text"]
    tracker = tracker_on(recognizer)
    again_ns = T0 + int((1.0 + len(pcm) / RATE + 1.5) * S)
    try:
        windows = said(tracker, np.concatenate([room(1.0, 1), pcm, room(1.5, 2), pcm, room(1.5, 3)]))
    finally:
        if tracker._worker is not None:
            tracker._worker.request(True, []).result(timeout=60.0)
        tracker.close()
    first = " ".join(t for end, t in windows if end <= again_ns + S // 5 and t)
    again = " ".join(t for end, t in windows if end > again_ns + S // 5 and t)
    assert pooled_wer([text], [first]) <= pooled_wer([text], [again]) + 0.15, (first, again)


def test_a_close_does_not_wait_for_a_search_that_cannot_finish_in_time(monkeypatch, recognizer, cards) -> None:
    """On a slow machine the search of a short sentence's held audio (its cepstral mean, then
    the search from it) takes longer than ``asr_wait_s``: the window close does not wait for it
    at all, and the sentence's words come with a later window."""
    import time

    real = recognizer._estimate_cmn

    def slow_estimate(pcm):
        time.sleep(1.0)
        return real(pcm)

    monkeypatch.setattr(recognizer, "_estimate_cmn", slow_estimate)
    tracker = SpeechTracker(SpeechSettings(asr_wait_s=0.2, vocabulary=SCENE))
    tracker._make_recognizer = lambda: recognizer
    tracker.warm_up()
    waits: list[float] = []  # each close's wait for the recogniser, ms
    close = tracker.close_window

    def close_noting_the_wait(*args):
        result = close(*args)
        waits.append(result.timings_ms["asr_wait"])
        return result

    tracker.close_window = close_noting_the_wait
    eight_of_spades = cards[: int(1.17 * RATE)]
    third_window = int(3.0 * RATE) // CHUNK

    def pause(i: int, chunk: AudioChunk) -> list[AudioChunk]:
        if i == third_window:
            time.sleep(2.5)  # the slow search ends meanwhile
        return [chunk]

    try:
        windows = said(tracker, np.concatenate([room(0.5, 1), eight_of_spades, room(4.33, 2)]), pause)
    finally:
        tracker.close()
    assert max(waits) < 150, waits  # never the whole wait (0.2 s) for a search that takes 1 s
    assert heard(windows[:2]) == {} and heard(windows[2:]) == {"spades": 1}, windows


def test_every_sample_is_searched_once(monkeypatch, cards) -> None:
    """The first ``cmn_lookahead_s`` of a stream is held until its cepstral mean is estimated,
    then searched: no decoder searches any audio twice (a search from the decoder's own mean
    before the estimate would be thrown away), and the sentence is heard."""
    from services.perception.audio import asr

    searched: dict[int, int] = {}

    class Counting:
        def __init__(self, decoder):
            self._decoder = decoder

        def process_raw(self, data, *args, **kwargs):
            searched[id(self)] = searched.get(id(self), 0) + len(data) // 2
            return self._decoder.process_raw(data, *args, **kwargs)

        def __getattr__(self, name):
            return getattr(self._decoder, name)

    real = asr.PocketSphinxRecognizer._new_decoder
    monkeypatch.setattr(asr.PocketSphinxRecognizer, "_new_decoder", lambda self, **f: Counting(real(self, **f)))
    recognizer = asr.PocketSphinxRecognizer()
    stream = recognizer.stream(None, combined=SCENE)  # the service's pair of streams
    searched.clear()
    for i in range(0, len(cards), CHUNK):
        for st in stream:
            st.feed(cards[i : i + CHUNK])
    words = [[w for w, _, _ in st.finish()] for st in stream]
    assert sorted(searched.values()) == [len(cards), len(cards)], searched
    general, combined = words
    assert {"spades", "hearts"} <= set(general) and set(SCENE) <= set(combined), words
