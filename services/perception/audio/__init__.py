"""Audio models: voice activity, speech recognition, active speaker.

Interfaces (stable; perception's per-cycle aggregation relies on them):

* ``VoiceActivityDetector(backend="webrtc"|"silero", **opts)`` with
  ``segments(pcm, sample_rate) -> [(start_s, end_s)]`` and ``is_speech(pcm, sample_rate)``;
* ``SpeechRecognizer`` protocol and ``make_recognizer("pocketsphinx"|"whisper", **opts)``:
  ``transcribe(pcm, sample_rate, vocabulary=None) -> str``;
* ``active_speaker(voice_segments, mouth_openness) -> track_id | None``.

Samples are always 1-D int16 numpy arrays; times are seconds from the first sample.
"""

from services.perception.audio.asr import (
    RECOGNIZERS,
    PocketSphinxRecognizer,
    SpeechRecognizer,
    WhisperRecognizer,
    make_recognizer,
    word_error_rate,
)
from services.perception.audio.speaker import active_speaker, mouth_motion
from services.perception.audio.vad import VAD_BACKENDS, VoiceActivityDetector

__all__ = [
    "RECOGNIZERS",
    "VAD_BACKENDS",
    "PocketSphinxRecognizer",
    "SpeechRecognizer",
    "VoiceActivityDetector",
    "WhisperRecognizer",
    "active_speaker",
    "make_recognizer",
    "mouth_motion",
    "word_error_rate",
]
