"""Speech over cycles on real sound (espeak-ng in room noise): streaming recognition with
word times, words in the scene of the window in which they were said, no word twice."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from common.messages import AudioChunk
from services.perception.speech import SpeechSettings, SpeechTracker

pytestmark = pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")
S = 1_000_000_000
T0 = 3 * S
RATE = 16000


def say(text: str) -> np.ndarray:
    from simulation.render.voice import synthesize

    return synthesize(text)


def track(placed: list[tuple[float, str]], seconds: float) -> np.ndarray:
    """Room noise with each text spoken from its start time (s)."""
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 40.0, int(seconds * RATE))
    for start, text in placed:
        pcm = say(text).astype(np.float64) * 0.4
        a = int(start * RATE)
        x[a : a + len(pcm)] += pcm[: len(x) - a]
    return np.clip(x, -32768, 32767).astype(np.int16)


def windows(
    audio: np.ndarray, cycle_s: float, vocabulary: list[str], language_model: str = "both", wait_s: float = 10.0
) -> list[str]:
    """Feed 40 ms chunks and close a window every ``cycle_s``; the transcript of each."""
    tracker = SpeechTracker(
        SpeechSettings(asr_wait_s=wait_s, language_model=language_model)
    )  # the test waits for recognition
    chunk = RATE // 25
    n_windows = int(len(audio) / RATE / cycle_s)
    out = []
    try:
        for w in range(n_windows):
            start, end = T0 + int(w * cycle_s * S), T0 + int((w + 1) * cycle_s * S)
            for i in range(int(w * cycle_s * RATE) // chunk, int((w + 1) * cycle_s * RATE) // chunk + 2):
                stamp = T0 + i * chunk * S // RATE
                if i * chunk < len(audio) and getattr(tracker, "_fed", -1) < i:
                    tracker.add(
                        AudioChunk(
                            index=i, stamp_ns=stamp, sample_rate=RATE, data=audio[i * chunk : (i + 1) * chunk].tobytes()
                        )
                    )
                    tracker._fed = i
            if wait_s < 1.0 and tracker._worker is not None:  # let the recogniser finish what was asked before
                tracker._worker.request(False, tracker._vocabulary).result(timeout=10.0)
            result = tracker.close_window(start, end, {}, vocabulary)
            out.append(" ".join(text for text, _, _ in result.texts))
    finally:
        tracker.close()
    return out


def test_stream_gives_words_with_their_times():
    from services.perception.audio.asr import PocketSphinxRecognizer

    audio = track([(0.5, "look over there at the red cup")], 3.5)
    recognizer = PocketSphinxRecognizer()
    stream = recognizer.stream(["red cup", "blue book"])
    stream.feed(audio[: int(1.2 * RATE)])
    assert stream.words() == []  # before its own cepstral mean: nothing (that search is redone)
    stream.feed(audio[int(1.2 * RATE) : int(2.0 * RATE)])
    partial = stream.words()  # mid-sentence, past the lookahead: the first words are there already
    assert partial and partial[0][0] == "look" and abs(partial[0][1] - 0.5) < 0.15
    stream.feed(audio[int(2.0 * RATE) :])
    final = stream.finish()
    assert [w for w, _, _ in final][-2:] == ["red", "cup"]
    assert all(a < b for _, a, b in final) and all(final[i][2] <= final[i + 1][1] + 1e-6 for i in range(len(final) - 1))


def test_each_window_gets_the_words_said_in_it():
    """One sentence per 1.5 s window: each transcript names its own object, not the other's."""
    audio = track([(0.2, "look at the red cup"), (1.65, "the blue book")], 4.5)
    heard = windows(audio, 1.5, ["small red object", "blue object"])
    assert "cup" in heard[0].split() and "book" not in heard[0].split(), heard
    assert "book" in heard[1].split() and "cup" not in heard[1].split(), heard


def test_a_sentence_across_two_windows_is_split_without_repeats():
    """Said across a window end, a sentence is split between the two windows: the first
    words in the first, the last words in the second, and together about as many words as
    one long window hears (nothing reported twice). The window end falls 1.6 s into the
    sentence, past the stream's first 1.5 s (before them it reports no words). The scene LM
    alone here: with both LMs each window may take the other LM's hypothesis."""
    audio = track([(1.4, "look at the red cup on the table")], 6.0)
    split = windows(audio, 3.0, ["red cup"], "scene")
    whole = windows(audio, 6.0, ["red cup"], "scene")[0].split()
    first, second = split[0].split(), split[1].split()
    assert first[:2] == ["look", "at"] and second[-1] == "table", split
    assert "look" not in second and "table" not in first, split
    assert abs(len(first) + len(second) - len(whole)) <= 1, (split, whole)


def test_words_recognised_too_late_for_their_window_come_with_the_next():
    """With no time to wait at a close, a finished sentence's words are not lost: they come
    with the next scene."""
    audio = track([(0.2, "look at the red cup")], 4.5)
    heard = windows(audio, 1.5, ["red cup"], "scene", wait_s=0.0)
    assert "cup" not in heard[0].split() and "cup" in " ".join(heard[1:]).split(), heard
