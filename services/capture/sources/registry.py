"""The registries of frame and audio sources by name, and the builders that pick from them."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from common.errors import ConfigError
from services.capture.base import AudioSource, FrameSource
from services.capture.sources.audio import MicrophoneSource, wav_source
from services.capture.sources.opencv import OpenCVSource
from services.capture.sources.orbbec import OrbbecSource
from services.capture.sources.realsense import RealSenseSource
from services.capture.sources.replay import ReplaySource
from services.capture.sources.scenario import ScenarioSource

log = logging.getLogger(__name__)


FrameBuilder = Callable[[Any], FrameSource]
AudioBuilder = Callable[[Any, FrameSource], AudioSource | None]


def _need(value: Any, flag: str, source: str) -> Any:
    if not value:
        raise ConfigError(f"capture source {source!r} needs --{flag}")
    return value


def _scenario_path(s: Any) -> Path:
    if s.scenario:
        return Path(s.scenario)
    from simulation import DEMO_SCENARIO

    return DEMO_SCENARIO


def _scenario(s: Any) -> FrameSource:
    from simulation.render import RenderSettings

    render = RenderSettings(width=s.width, height=s.height, fps=s.fps, seed=s.seed)
    return ScenarioSource(_scenario_path(s), render, s.loop, s.chunk_ms, s.prerender)  # type: ignore[return-value]


SOURCES: dict[str, FrameBuilder] = {
    "realsense": lambda s: RealSenseSource(s.device or None, s.width, s.height, s.fps, s.bag),  # type: ignore[return-value]
    "orbbec": lambda s: OrbbecSource(s.width, s.height, s.fps),  # type: ignore[return-value]
    "opencv": lambda s: OpenCVSource(s.device or 0, s.width, s.height, s.fps, s.robot_model),  # type: ignore[return-value]
    "replay": lambda s: ReplaySource(_need(s.recording, "recording", "replay"), s.loop, s.chunk_ms),  # type: ignore[return-value]
    "scenario": _scenario,
}


def _auto_audio(s: Any, frames: FrameSource) -> AudioSource | None:
    own = frames.audio()
    if own is not None:
        return own
    try:
        return MicrophoneSource(s.audio_device, s.chunk_ms)  # type: ignore[return-value]
    except Exception as exc:  # MissingDependency or PortAudio missing
        log.warning("no audio: %s", exc)
        return None


AUDIO_SOURCES: dict[str, AudioBuilder] = {
    "auto": _auto_audio,
    "source": lambda s, frames: frames.audio(),
    "microphone": lambda s, frames: MicrophoneSource(s.audio_device, s.chunk_ms),  # type: ignore[return-value]
    "wav": lambda s, frames: wav_source(_need(s.wav, "wav", "wav"), s.chunk_ms, s.loop),  # type: ignore[return-value]
    "none": lambda s, frames: None,
}


def make_source(settings: Any) -> FrameSource:
    """The frame source named by ``settings.source``."""
    try:
        return SOURCES[settings.source](settings)
    except KeyError:
        raise ConfigError(f"unknown capture source {settings.source!r}; known: {sorted(SOURCES)}") from None


def make_audio(settings: Any, frames: FrameSource) -> AudioSource | None:
    """The audio source named by ``settings.audio`` (``auto``: the frame source's, else the microphone)."""
    try:
        builder = AUDIO_SOURCES[settings.audio]
    except KeyError:
        raise ConfigError(f"unknown audio source {settings.audio!r}; known: {sorted(AUDIO_SOURCES)}") from None
    return builder(settings, frames)
