"""pocketsphinx decoders in a process of their own (services.perception.audio.decoder_process):
the same words as in this process, the interpreter lock free while they decode, faults."""

from __future__ import annotations

import shutil
import threading
import time

import numpy as np
import pytest

from services.perception.audio.asr import PocketSphinxRecognizer
from services.perception.audio.decoder_process import MAX_UNANSWERED, DecoderError, DecoderHost

RATE = 16000
needs_voice = pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")


def _speech(text: str) -> np.ndarray:
    from simulation.render.voice import synthesize

    rng = np.random.default_rng(3)
    pcm = synthesize(text).astype(np.float64) * 0.4
    x = rng.normal(0.0, 40.0, len(pcm) + RATE)
    x[RATE // 2 : RATE // 2 + len(pcm)] += pcm
    return np.clip(x, -32768, 32767).astype(np.int16)


def _decode(recognizer: PocketSphinxRecognizer, audio: np.ndarray) -> list[list[str]]:
    """The words of a general + combined stream pair fed in 40 ms chunks."""
    pair = recognizer.stream(combined=["red cup", "blue book"])
    for stream in pair:
        for i in range(0, len(audio), RATE // 25):
            stream.feed(audio[i : i + RATE // 25])
    return [[w for w, _, _ in stream.finish()] for stream in pair]


@needs_voice
def test_the_decoder_process_hears_what_this_process_hears():
    audio = _speech("look at the red cup please")
    local = _decode(PocketSphinxRecognizer(), audio)
    remote = _decode(PocketSphinxRecognizer(own_process=True), audio)
    assert remote == local and "cup" in remote[1]


@needs_voice
def test_the_cepstral_mean_is_estimated_in_the_decoder_process_as_here():
    """Every stream estimates its mean: with ``own_process`` that search runs in the child (not
    under this process's interpreter lock) and gives the same mean as here."""
    from services.perception.audio.decoder_process import RemoteDecoder

    audio = _speech("look at the red cup please")[: int(1.5 * RATE)]
    remote = PocketSphinxRecognizer(own_process=True)
    assert isinstance(remote._keyword_decoder(), RemoteDecoder)
    assert remote._estimate_cmn(audio) == PocketSphinxRecognizer()._estimate_cmn(audio) is not None


def _python_progress_during(decode) -> tuple[int, float]:
    """Loops a second Python thread makes while ``decode`` runs in this one, and its seconds."""
    count, stop = [0], threading.Event()

    def spin() -> None:
        while not stop.is_set():
            count[0] += 1

    spinner = threading.Thread(target=spin)
    spinner.start()
    time.sleep(0.05)
    try:
        before, started = count[0], time.perf_counter()
        decode()
        return count[0] - before, time.perf_counter() - started
    finally:
        stop.set()
        spinner.join()


def test_decoding_leaves_the_interpreter_lock_to_other_threads():
    """One process_raw call on 8 s of audio: in this process another thread hardly runs Python
    during it (the binding keeps the lock; it gets a switch interval or two at the edges); in the
    decoder process the other thread runs throughout. Compared as loops per second of decode."""
    audio = np.random.default_rng(0).normal(0, 2000, 8 * RATE).astype(np.int16).tobytes()
    options = {"samprate": RATE, "loglevel": "FATAL"}

    def decode_with(decoder) -> None:
        decoder.start_utt()
        decoder.process_raw(audio, False, False)
        decoder.end_utt()

    import pocketsphinx

    host = DecoderHost()
    try:
        local, remote = pocketsphinx.Decoder(**options), host.decoder(**options)
        here, here_s = _python_progress_during(lambda: decode_with(local))
        there, there_s = _python_progress_during(lambda: decode_with(remote))
    finally:
        host.close()
    assert here_s > 0.1 and there_s > 0.1, (here_s, there_s)  # long enough to tell
    assert there / there_s > 5 * here / here_s, (here, here_s, there, there_s)


def test_a_failed_call_names_the_error_and_the_decoder_goes_on():
    host = DecoderHost()
    try:
        decoder = host.decoder(samprate=RATE, loglevel="FATAL")
        with pytest.raises(DecoderError, match="RuntimeError"):
            decoder.end_utt()  # no utterance was started
        decoder.start_utt()
        decoder.process_raw(bytes(3200), False, False)
        decoder.end_utt()
        assert all(isinstance(segment.word, str) for segment in decoder.seg())
    finally:
        host.close()


def test_audio_is_sent_ahead_and_a_failure_comes_back_with_the_decoders_next_call():
    """process_raw returns before the child has decoded (many chunks queue in the pipe, their
    answers read later); one that failed in the child is raised at that decoder's next call, and
    another decoder of the same process is not disturbed."""
    host = DecoderHost()
    try:
        bad, good = (host.decoder(samprate=RATE, loglevel="FATAL") for _ in range(2))
        good.start_utt()
        chunk = np.random.default_rng(2).normal(0, 300, RATE // 25).astype(np.int16).tobytes()
        started = time.perf_counter()
        for _ in range(50):  # 2 s of audio
            good.process_raw(chunk, False, False)
        bad.process_raw("not audio", False, False)  # fails in the child (TypeError)
        sent = time.perf_counter() - started
        good.end_utt()  # waits for the 50 decodes
        decoded = time.perf_counter() - started
        assert sent < 0.5 * decoded, (sent, decoded)
        good.start_utt()
        for _ in range(3 * MAX_UNANSWERED):  # the sender waits once this many are outstanding
            good.process_raw(chunk, False, False)
            assert len(host._unanswered) <= MAX_UNANSWERED
        good.end_utt()
        with pytest.raises(DecoderError, match="TypeError"):
            bad.seg()
        bad.start_utt()  # the failure was raised once; the decoder goes on
        bad.process_raw(chunk, False, False)
        bad.end_utt()
        assert isinstance(good.seg(), list) and isinstance(bad.seg(), list)
    finally:
        host.close()


def test_a_killed_decoder_process_fails_its_stream_and_the_next_stream_works():
    recognizer = PocketSphinxRecognizer(own_process=True)
    host = recognizer._host
    audio = np.random.default_rng(1).normal(0, 300, RATE).astype(np.int16)
    stream = recognizer.stream()
    stream.feed(audio[: RATE // 2])  # held until the stream has its cepstral mean
    host._proc.kill()
    host._proc.wait(timeout=5)
    stream.feed(audio[RATE // 2 :])
    with pytest.raises(DecoderError):
        stream.finish()  # its utterance was in the process that died
    assert recognizer.decoder_errors == 1
    again = recognizer.stream()  # a new process, a new decoder
    again.feed(audio)
    again.finish()
    assert host.alive() and host.generation == 2
    recognizer._host.close()
