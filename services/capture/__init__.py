"""Capture: camera/microphone sources behind one interface, the recording format, the capture node.

``make_source(settings)`` / ``make_audio(settings, frames)`` build sources from the SOURCES and
AUDIO_SOURCES registries; ``serve(node, settings)`` (node.py) is ``rgs run capture`` on an open
node and ``run_capture(bus, settings)`` runs it on its own session.
"""

from services.capture.base import AudioBlock, AudioSource, CameraCalibration, FrameSource, RgbdFrame
from services.capture.core import Capture, camera_info
from services.capture.node import run_capture, serve
from services.capture.settings import Settings
from services.capture.sources import AUDIO_SOURCES, SOURCES, make_audio, make_source

__all__ = [
    "AUDIO_SOURCES",
    "SOURCES",
    "AudioBlock",
    "AudioSource",
    "Capture",
    "Settings",
    "FrameSource",
    "CameraCalibration",
    "RgbdFrame",
    "camera_info",
    "make_audio",
    "make_source",
    "run_capture",
    "serve",
]
