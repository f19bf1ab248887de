"""The scenario renderer as a frame source with its own audio (offline).

Rendering a frame costs about as much CPU as perception's models on it (some 70 ms at 640x480
on one core), which a real camera, on its own board, does not take from the host. With
``prerender`` every frame is rendered when the source opens, before the capture's clock starts,
and then only played back (in real time when the node paces it): the host's cores go to the
services as they would beside a camera. Without it each frame is rendered as it is read.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

from services.capture.base import AudioSource, CameraCalibration, RgbdFrame
from services.capture.sources.audio import ArrayAudioSource

log = logging.getLogger(__name__)


class ScenarioSource:
    """The scenario renderer as a camera + microphone (offline; the node paces it)."""

    live = False

    def __init__(
        self,
        scenario: str | Path | Any,
        settings: Any = None,
        loop: bool = False,
        chunk_ms: int = 40,
        prerender: bool = False,
    ):
        from common.scenario import Scenario, load_scenario
        from simulation.render import RenderSettings, ScenarioRenderer

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.renderer = ScenarioRenderer(sc, settings=settings or RenderSettings())
        self.name = f"scenario:{sc.name}"
        self.loop, self.chunk_ms = loop, chunk_ms
        self._i = 0
        self.finished = False
        self.prerender = prerender
        self._frames: list[Any] | None = None
        self.prerender_s: float | None = None  # how long rendering every frame took

    def open(self) -> CameraCalibration:
        cam = self.renderer.camera
        self._i, self.finished = 0, False
        if self.prerender and self._frames is None:
            started = time.perf_counter()
            self._frames = [self._played(k) for k in range(self.renderer.n_frames)]  # no instance labels kept
            self.renderer.audio  # noqa: B018 - the speech too, before the clock starts
            self.prerender_s = time.perf_counter() - started
            log.info("%s: %d frames rendered ahead in %.1f s", self.name, len(self._frames), self.prerender_s)
        return CameraCalibration(
            cam.width,
            cam.height,
            cam.fx,
            cam.fy,
            cam.cx,
            cam.cy,
            cam.depth_scale,
            True,
            [],
            cam.T_base_cam.copy(),
            self.name,
        )

    def read(self) -> RgbdFrame | None:
        n = self.renderer.n_frames
        if self._i >= n and not self.loop:
            self.finished = True
            return None
        lap, k = divmod(self._i, n)
        f = self._frames[k] if self._frames is not None else self._played(k)
        self._i += 1
        return RgbdFrame(self._i - 1, f.t_s + lap * self.renderer.duration_s, f.color, f.depth)

    def _played(self, k: int) -> RgbdFrame:
        """Frame ``k`` as the camera gives it (colour, depth, time in the first lap)."""
        f = self.renderer.frame(k)
        return RgbdFrame(k, f.t_s, f.color, f.depth)

    def audio(self) -> AudioSource:
        return ArrayAudioSource(self.renderer.audio, self.chunk_ms, self.name, self.loop)

    def close(self) -> None:
        pass
