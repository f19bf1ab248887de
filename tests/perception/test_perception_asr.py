"""Speech recognition on real read speech (tests/data/speech) through the service's own
path (``speech.transcribe_recording``: voice activity, the voice gate, noise suppression,
streaming pocketsphinx with the combined language model): word error on clean speech,
scene words in 10 dB white and pink noise, out-of-domain speech not forced onto scene
words, no words from noise alone, and ``rgs perceive --audio`` on the same path."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from services.perception.audio.bench import (
    OOD_VOCABULARY,
    colored_noise,
    pooled_wer,
    recognise,
    recordings,
)
from services.perception.audio.denoise import NoiseSuppressor, noise_spectrum

RATE = 16000


@pytest.fixture(scope="module")
def recognizer():
    """One pocketsphinx recogniser for the module (it caches its decoders, as the service's does)."""
    from services.perception.audio import make_recognizer

    return make_recognizer("pocketsphinx")


NOISE_TEST = "test_scene_words_are_heard_in_10_db_noise"


@pytest.fixture(scope="module", autouse=True)
def noise_recall(request):
    """The scene-word measurements in noise of the selected noise tests, started with the module
    in processes of their own: they run while the module's other tests decode here."""
    from tests.perception.asr_noise import NoiseJobs

    kinds = [
        item.callspec.params["kind"]
        for item in request.session.items
        if item.module is request.module and item.originalname == NOISE_TEST and hasattr(item, "callspec")
    ]
    jobs = NoiseJobs(kinds)
    yield jobs
    jobs.close()


@pytest.fixture(scope="module")
def items():
    return recordings()


@pytest.fixture(scope="module")
def refs(items):
    return [text for _, _, text, _ in items]


# ----------------------------------------------------------------------- parts


def test_the_noise_suppressor_passes_clean_audio_and_lowers_noise() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(0, 3000, RATE).astype(np.int16)
    silent = NoiseSuppressor(np.zeros(257))
    y = np.concatenate([silent.process(x[i : i + 640]) for i in range(0, len(x), 640)] + [silent.flush()])
    assert len(y) == len(x) and np.array_equal(y, x)  # no noise: unchanged, same length, no delay
    noisy = NoiseSuppressor(noise_spectrum(x[: RATE // 2]))
    y = np.concatenate([noisy.process(x[i : i + 333]) for i in range(0, len(x), 333)] + [noisy.flush()])
    assert len(y) == len(x) and np.std(y) < 0.15 * np.std(x)  # noise alone: down to the gain floor
    assert noise_spectrum(x[:600]) is None  # too little non-voiced audio to estimate from


def test_merge_puts_confident_scene_words_in_by_time() -> None:
    from services.perception.audio.asr import merge_words

    general = [("look", 0.0, 0.3, 1.0), ("it", 0.3, 0.4, 0.6), ("and", 0.4, 0.6, 0.4), ("kill", 0.6, 1.0, 0.2)]
    combined = [("look", 0.0, 0.3, 1.0), ("at", 0.3, 0.4, 0.9), ("red", 0.45, 0.65, 0.8), ("cup", 0.65, 1.0, 0.7)]
    words = [w for w, *_ in merge_words(general, combined, {"red", "cup"}, 0.3)]
    assert words == ["look", "it", "red", "cup"]  # scene words replace what they overlap; "at" is no scene word
    assert [w for w, *_ in merge_words(general, combined, {"red", "cup"}, 0.75)] == ["look", "it", "red", "kill"]


def test_the_cepstral_mean_estimate_is_the_batch_mean_of_its_audio_alone(recognizer, items) -> None:
    """The mean a first stream restarts from: pocketsphinx's batch mean of the audio, as a fresh
    general-model decoder computes it, whatever was estimated before."""
    import pocketsphinx

    a, b = items[3][1][: 5 * RATE // 2], items[5][1][: 5 * RATE // 2]
    first = recognizer._estimate_cmn(a)
    recognizer._estimate_cmn(b)
    assert recognizer._estimate_cmn(a) == first
    decoder = pocketsphinx.Decoder(samprate=RATE, loglevel="FATAL")
    decoder.start_utt()
    decoder.process_raw(a.tobytes(), False, True)
    decoder.end_utt()
    assert np.allclose([float(v) for v in first.split(",")], [float(v) for v in decoder.get_cmn().split(",")])


# ----------------------------------------------------------------------- the service's path


def test_noise_alone_gives_no_words(recognizer) -> None:
    """White, pink and brown noise at -40, -20 and -6 dBFS through the whole path."""
    from services.perception.speech import SpeechSettings, transcribe_recording

    for kind in ("white", "pink", "brown"):
        x = np.concatenate(
            [colored_noise(kind, RATE, seed) * 10 ** (db / 20) for seed, db in enumerate((-40, -20, -6))]
        )
        pcm = np.clip(np.round(x * 32768), -32768, 32767).astype(np.int16)
        heard = transcribe_recording(pcm, RATE, SpeechSettings(asr_wait_s=30.0), ["red cup"], recognizer=recognizer)
        assert heard.segments == [] and heard.transcript == "", (kind, heard)


def test_perceive_audio_runs_the_service_path(monkeypatch, recognizer) -> None:
    """``rgs perceive --audio`` goes through transcribe_recording with the combined model and
    the vocabulary as scene words; a recording without voice opens no recognition stream."""
    import services.perception.speech as speech
    from services.perception.audio import asr
    from services.perception.perceive import perceive_audio

    opened = []
    real_open = asr.open_stream

    def spy(rec, vocabulary=None, language_model="combined", *args, **kwargs):
        opened.append((language_model, list(vocabulary or [])))
        return real_open(rec, vocabulary, language_model, *args, **kwargs)

    monkeypatch.setattr(asr, "open_stream", spy)
    real_transcribe = speech.transcribe_recording
    monkeypatch.setattr(
        speech, "transcribe_recording", lambda *a, **k: real_transcribe(*a, **{**k, "recognizer": recognizer})
    )
    from services.perception.audio.bench import RECORDINGS

    args = argparse.Namespace(audio=str(RECORDINGS / "goforward.wav"), vocabulary="forward, meters", asr=None)
    out = perceive_audio(args)
    assert len(out["segments"]) == 1 and {"forward", "ten", "meters"} <= set(out["transcript"].split()), out
    assert opened and all(lm == "combined" and "forward" in v and "meters" in v for lm, v in opened), opened
    opened.clear()
    out = perceive_audio(argparse.Namespace(audio=str(RECORDINGS / "bell.wav"), vocabulary="", asr=None))
    assert out["segments"] == [] and out["transcript"] == "" and opened == [], (out, opened)


@pytest.mark.slow
def test_word_error_on_real_read_speech(recognizer, items, refs) -> None:
    """The combined model with the service's default vocabulary (everyday objects): pooled
    word error at most 0.25 over the read-speech recordings."""
    hyps = recognise(items, "combined", [], recognizer)
    assert pooled_wer(refs, hyps) <= 0.25, list(zip(refs, hyps))


@pytest.mark.slow
def test_a_vocabulary_does_not_force_out_of_domain_speech(recognizer, items, refs) -> None:
    """Scene words none of the recordings says: the word error stays within 0.05 of the
    general model's (the scene model alone gives about 1.1 there)."""
    general = pooled_wer(refs, recognise(items, "general", [], recognizer))
    combined = pooled_wer(refs, recognise(items, "combined", list(OOD_VOCABULARY), recognizer))
    assert combined <= general + 0.05, (general, combined)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["white", "pink"])
def test_scene_words_are_heard_in_10_db_noise(noise_recall, kind: str) -> None:
    """The recordings' content words as the scene vocabulary, one noise draw at 10 dB SNR (``rgs
    bench perception`` takes three: 0.63 vs 0.31 white, 0.77 vs 0.56 pink): the combined model
    hears clearly more of them than the general one, and the target is 75 % (one draw: missed
    so far, docs/perception.md).
    The recognitions run in a process of their own (``tests/perception/asr_noise.py``)."""
    got = noise_recall.result(kind)
    assert got["combined"] >= got["general"] + 0.1, got
    if got["combined"] < 0.75:
        pytest.xfail(f"scene words heard in 10 dB {kind} noise: {got['combined']:.2f}, target 0.75")
