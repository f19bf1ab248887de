"""Capture sources behind one interface (``base.FrameSource`` / ``base.AudioSource``), one module per kind.

Frame sources: ``realsense`` (pyrealsense2), ``orbbec`` (pyorbbecsdk2), ``opencv`` (any
OpenCV camera, video file or URL: colour only, depth missing and said so), ``replay`` (an
RGS recording folder, see ``recording.py``) and ``scenario`` (the scenario renderer).
Audio sources (``audio.py``): ``microphone`` (sounddevice), ``wav`` (a WAV file), ``source``
(the audio of the frame source: a recording's or a scenario's), ``none``. ``registry.py``
names them for ``make_source`` / ``make_audio``. The device SDKs and cv2 are imported only
when a source that needs them is built or opened.
"""

from services.capture.sources.audio import ArrayAudioSource, MicrophoneSource, wav_source
from services.capture.sources.opencv import OpenCVSource, spec_intrinsics
from services.capture.sources.orbbec import OrbbecSource
from services.capture.sources.realsense import RealSenseSource
from services.capture.sources.registry import (
    AUDIO_SOURCES,
    SOURCES,
    AudioBuilder,
    FrameBuilder,
    make_audio,
    make_source,
)
from services.capture.sources.replay import ReplaySource
from services.capture.sources.scenario import ScenarioSource

__all__ = [
    "AUDIO_SOURCES",
    "SOURCES",
    "ArrayAudioSource",
    "AudioBuilder",
    "FrameBuilder",
    "MicrophoneSource",
    "OpenCVSource",
    "OrbbecSource",
    "RealSenseSource",
    "ReplaySource",
    "ScenarioSource",
    "make_audio",
    "make_source",
    "spec_intrinsics",
    "wav_source",
]
