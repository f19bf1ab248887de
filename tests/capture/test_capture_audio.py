"""Audio models on real sound: espeak-ng speech, synthetic white/pink/brown noise."""

from __future__ import annotations

import wave

import numpy as np
import pytest

from common.audio import read_wav, resample, write_wav
from common.errors import ConfigError, RejectedInput
from services.perception.audio import VoiceActivityDetector, active_speaker, make_recognizer, word_error_rate
from tests.capture.conftest import noise

VOCAB = ["red cup", "blue book", "green bottle", "alice", "bob"]


@pytest.fixture(scope="module")
def recognizer():
    return make_recognizer("pocketsphinx")


def _in_noise(speech: np.ndarray, lead_s: float = 0.5, tail_s: float = 0.5, dbfs: float = -45.0) -> np.ndarray:
    pad = np.zeros(int(lead_s * 16000), np.int16), np.zeros(int(tail_s * 16000), np.int16)
    x = np.concatenate([pad[0], speech, pad[1]]).astype(np.int32)
    return np.clip(x + noise("pink", len(x), dbfs, seed=3), -32768, 32767).astype(np.int16)


def test_red_cup_transcript_contains_cup(say, recognizer) -> None:
    audio = _in_noise(say("look at the red cup"))
    text = recognizer.transcribe(audio, 16000, vocabulary=VOCAB)
    assert "cup" in text.split(), text


def test_scene_vocabulary_lowers_word_error(say, recognizer) -> None:
    sentences = ["look at the red cup", "please look at the blue book on the table", "hello robot can you see me"]
    plain = [word_error_rate(s, recognizer.transcribe(_in_noise(say(s)), 16000)) for s in sentences]
    scene = [word_error_rate(s, recognizer.transcribe(_in_noise(say(s)), 16000, VOCAB)) for s in sentences]
    assert np.mean(scene) < np.mean(plain)
    assert np.mean(scene) <= 0.25, scene


def test_recognizer_resamples_other_rates(say, recognizer) -> None:
    audio = _in_noise(say("look at the red cup"))
    at_48k = resample(audio, 16000, 48000)
    assert "cup" in recognizer.transcribe(at_48k, 48000, VOCAB).split()


def test_recognizer_rejects_bad_input(recognizer) -> None:
    with pytest.raises(RejectedInput):
        recognizer.transcribe(np.zeros(16000, np.float32), 16000)
    assert recognizer.transcribe(np.zeros(100, np.int16), 16000) == ""


def test_unknown_or_unconfigured_recognizers_are_clear_errors() -> None:
    with pytest.raises(ConfigError, match="unknown speech recognizer"):
        make_recognizer("nope")
    with pytest.raises(ConfigError, match="model_dir"):
        make_recognizer("whisper")


@pytest.mark.parametrize("kind", ["white", "pink", "brown"])
@pytest.mark.parametrize("dbfs", [-40.0, -20.0, -10.0])
def test_vad_stays_quiet_on_noise(kind: str, dbfs: float) -> None:
    vad = VoiceActivityDetector()
    x = noise(kind, 16000 * 4, dbfs, seed=int(-dbfs))
    assert vad.segments(x, 16000) == []
    assert not vad.is_speech(x, 16000)


def test_vad_stays_quiet_when_noise_rises_between_windows() -> None:
    vad = VoiceActivityDetector()
    quiet = noise("pink", 24000, -50.0, seed=1)
    loud = noise("white", 24000, -15.0, seed=2)
    assert vad.segments(quiet, 16000) == []
    assert vad.segments(loud, 16000) == []  # the remembered floor is low, the voicing gate holds


def _onset(speech: np.ndarray) -> float:
    loud = np.flatnonzero(np.abs(speech.astype(np.int32)) > 0.05 * np.abs(speech.astype(np.int32)).max())
    return loud[0] / 16000


def test_vad_finds_speech_onsets_in_noise(say) -> None:
    a, b = say("look at the red cup"), say("hello robot")
    gap = np.zeros(16000, np.int16)
    x = _in_noise(np.concatenate([a, gap, b]), lead_s=0.7, tail_s=0.6, dbfs=-40.0)
    truth = [0.7 + _onset(a), 0.7 + len(a) / 16000 + 1.0 + _onset(b)]
    segments = VoiceActivityDetector().segments(x, 16000)
    assert len(segments) == 2, segments
    for (start, end), onset in zip(segments, truth):
        assert abs(start - onset) <= 0.1, (segments, truth)
        assert end > start


def test_vad_rejects_non_int16_and_multichannel() -> None:
    vad = VoiceActivityDetector()
    with pytest.raises(RejectedInput):
        vad.segments(np.zeros(16000, np.float64), 16000)
    with pytest.raises(RejectedInput):
        vad.segments(np.zeros((16000, 2), np.int16), 16000)
    with pytest.raises(ConfigError):
        VoiceActivityDetector("nope")


def test_active_speaker_is_the_mouth_that_moves_while_voice_is_active() -> None:
    t = np.arange(0, 3, 1 / 15)
    voice = [(1.0, 2.0)]
    talking = [(float(s), 0.3 * abs(np.sin(9 * s)) if 1.0 <= s <= 2.0 else 0.02) for s in t]
    still = [(float(s), 0.05) for s in t]
    chewing = [(float(s), 0.3 * abs(np.sin(9 * s))) for s in t]  # moves all along: not speech-locked
    assert active_speaker(voice, {"a": talking, "b": still, "c": chewing}) == "a"
    assert active_speaker(voice, {"b": still, "c": chewing}) is None
    assert active_speaker([], {"a": talking}) is None


def test_wav_round_trip_and_formats(tmp_path) -> None:
    x = noise("pink", 8000, -20.0)
    write_wav(tmp_path / "a.wav", x, 16000)
    y, rate = read_wav(tmp_path / "a.wav")
    assert rate == 16000 and np.array_equal(x, y)
    stereo24 = tmp_path / "b.wav"
    with wave.open(str(stereo24), "wb") as w:
        w.setnchannels(2)
        w.setsampwidth(3)
        w.setframerate(22050)
        s = (np.arange(2205) % 100 * 300).astype(np.int32) << 8
        frames = np.stack([s, s], 1).reshape(-1)
        w.writeframes(b"".join(int(v).to_bytes(3, "little", signed=True) for v in frames))
    mono, rate = read_wav(stereo24)
    assert rate == 22050 and mono.shape == (2205,) and mono.dtype == np.int16
    assert np.array_equal(mono, (np.arange(2205) % 100 * 300).astype(np.int16))


def test_missing_and_corrupt_wav_are_clear_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        read_wav(tmp_path / "none.wav")
    (tmp_path / "junk.wav").write_bytes(b"this is not a wav file at all")
    with pytest.raises(ConfigError, match="not a readable PCM WAV"):
        read_wav(tmp_path / "junk.wav")
    write_wav(tmp_path / "ok.wav", noise("white", 16000, -20.0))
    data = (tmp_path / "ok.wav").read_bytes()
    (tmp_path / "cut.wav").write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match="truncated"):
        read_wav(tmp_path / "cut.wav")
    write_wav(tmp_path / "empty.wav", np.zeros(0, np.int16))
    with pytest.raises(ConfigError, match="no audio samples"):
        read_wav(tmp_path / "empty.wav")
