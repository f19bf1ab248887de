"""Speech for rendered scenes comes from the espeak-ng library of the ``espeakng-loader`` wheel:
no system package, the same sound for the same sentence, and a clear error where no engine is."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from common.errors import MissingDependency
from services.perception.audio.vad import VoiceActivityDetector
from simulation.render import voice


@pytest.fixture
def fresh(monkeypatch, tmp_path):
    """No engine found yet, nothing in memory, an empty cache folder."""
    monkeypatch.setattr(voice, "_ENGINE", [])
    monkeypatch.setattr(voice, "_MEMORY", {})
    monkeypatch.setenv("RGS_CACHE_DIR", str(tmp_path))
    return tmp_path


@pytest.fixture
def no_program(monkeypatch, tmp_path):
    """A PATH without the espeak-ng program, and ``shutil.which`` that finds nothing."""
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    monkeypatch.setattr(shutil, "which", lambda *_a, **_k: None)


def test_speech_renders_without_the_espeak_program(fresh, no_program) -> None:
    pcm = voice.synthesize("look at the red cup")
    assert voice.speech_engine().name.startswith("libespeak-ng ")
    segments = VoiceActivityDetector().segments(pcm, 16000)
    assert len(segments) == 1, segments
    start, end = segments[0]
    assert 0.9 < end - start < 2.0  # five words at 165 words per minute
    assert list(fresh.glob("espeak/*.wav"))  # cached on disk


def test_a_sentence_sounds_the_same_whatever_was_said_before(fresh) -> None:
    engine = voice.require_engine()
    first = engine.speak("please hand me the green bottle", "en-us", 38, 165)
    engine.speak("something else, at another pitch and speed", "en-us", 66, 120)
    assert np.array_equal(engine.speak("please hand me the green bottle", "en-us", 38, 165), first)


def test_the_cache_key_names_the_engine(fresh, monkeypatch) -> None:
    """A new engine version speaks again instead of reusing another version's sound."""
    voice.synthesize("the cache knows its engine")
    engine = voice.require_engine()
    monkeypatch.setattr(engine, "name", engine.name + "-other")
    calls = []
    speak = engine.speak
    monkeypatch.setattr(engine, "speak", lambda *a: calls.append(a) or speak(*a))
    voice.synthesize("the cache knows its engine")
    assert len(calls) == 1 and len(list(fresh.glob("espeak/*.wav"))) == 2


def test_no_engine_at_all_says_what_to_install(fresh, no_program, monkeypatch) -> None:
    monkeypatch.setattr(voice, "wheel_paths", lambda: None)
    assert voice.speech_engine() is None
    with pytest.raises(MissingDependency, match=r"no speech engine.*espeakng-loader.*apt-get install espeak-ng"):
        voice.synthesize("hello")
