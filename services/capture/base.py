"""What every capture source yields: RGB-D frames, audio blocks and the camera's intrinsics.

Times are media seconds since the source started (``t_s``); the capture node turns them into
wall-clock stamps. Colour is RGB uint8 (H, W, 3); depth is uint16 aligned to colour with
metres = value · depth_scale and 0 = invalid, or None when the source has no depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class CameraCalibration:
    """Pinhole intrinsics in pixels; ``T_base_cam`` only when the source knows it."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 0.001
    has_depth: bool = True
    distortion: list[float] = field(default_factory=list)
    T_base_cam: np.ndarray | None = None
    source: str = ""


@dataclass
class RgbdFrame:
    index: int
    t_s: float
    color: np.ndarray
    depth: np.ndarray | None = None


@dataclass
class AudioBlock:
    """Mono int16 samples; ``t_s`` is the time of the first sample."""

    t_s: float
    pcm: np.ndarray
    sample_rate: int = 16000


class FrameSource(Protocol):
    """A camera or a stand-in. ``live`` sources pace themselves; others are paced by the node."""

    name: str
    live: bool

    def open(self) -> CameraCalibration: ...

    def read(self) -> RgbdFrame | None:
        """The next frame, or None at the end of the stream (or on a read timeout, live)."""

    def close(self) -> None: ...

    def audio(self) -> AudioSource | None:
        """The audio that belongs to this source (a recording's or a scenario's), if any."""


class AudioSource(Protocol):
    name: str
    live: bool
    sample_rate: int

    def open(self) -> None: ...

    def read(self) -> AudioBlock | None:
        """The next block, or None at the end of the stream."""

    def close(self) -> None: ...


def ended(source: object) -> bool:
    """Whether a source reported its end (offline sources set ``finished``)."""
    return bool(getattr(source, "finished", False))
