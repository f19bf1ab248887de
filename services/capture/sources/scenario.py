"""The scenario renderer as a frame source with its own audio (offline)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from services.capture.base import AudioSource, CameraCalibration, RgbdFrame
from services.capture.sources.audio import ArrayAudioSource


class ScenarioSource:
    """The scenario renderer as a camera + microphone (offline; the node paces it)."""

    live = False

    def __init__(self, scenario: str | Path | Any, settings: Any = None, loop: bool = False, chunk_ms: int = 40):
        from common.scenario import Scenario, load_scenario
        from simulation.render import RenderSettings, ScenarioRenderer

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.renderer = ScenarioRenderer(sc, settings=settings or RenderSettings())
        self.name = f"scenario:{sc.name}"
        self.loop, self.chunk_ms = loop, chunk_ms
        self._i = 0
        self.finished = False

    def open(self) -> CameraCalibration:
        cam = self.renderer.camera
        self._i, self.finished = 0, False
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
        f = self.renderer.frame(k)
        self._i += 1
        return RgbdFrame(self._i - 1, f.t_s + lap * self.renderer.duration_s, f.color, f.depth)

    def audio(self) -> AudioSource:
        return ArrayAudioSource(self.renderer.audio, self.chunk_ms, self.name, self.loop)

    def close(self) -> None:
        pass
