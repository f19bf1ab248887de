"""Capture: camera/microphone sources behind one interface, the recording format, the capture node.

``make_source(settings)`` / ``make_audio(settings, frames)`` build sources from the SOURCES and
AUDIO_SOURCES registries; ``run_capture(bus, settings)`` runs the node (``rgs run capture``).
"""

from services.capture.base import AudioBlock, AudioSource, CameraCalibration, FrameSource, RgbdFrame
from services.capture.core import (
    Capture,
    CaptureSettings,
    camera_info,
    run_capture,
)
from services.capture.sources import AUDIO_SOURCES, SOURCES, make_audio, make_source

__all__ = [
    "AUDIO_SOURCES",
    "SOURCES",
    "AudioBlock",
    "AudioSource",
    "Capture",
    "CaptureSettings",
    "FrameSource",
    "CameraCalibration",
    "RgbdFrame",
    "camera_info",
    "make_audio",
    "make_source",
    "run_capture",
]
