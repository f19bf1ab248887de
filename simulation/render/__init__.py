"""Scenario renderer: a scenario file (common/scenario.py) → colour, depth and audio streams.

``ScenarioRenderer(scenario, camera=None, settings=None)`` renders through the robot model's
camera (``RenderCamera.from_robot``); ``frame(i)`` gives one RenderedFrame (RGB, uint16 depth,
instance labels), ``audio`` the 16 kHz track and ``speech`` the utterances with their times.
The capture node plays it as ``--source scenario --scenario FILE``.
"""

from simulation.render.renderer import RenderedFrame, RenderSettings, ScenarioRenderer, SpeechSpan
from simulation.render.scene import RenderCamera

__all__ = ["RenderCamera", "RenderSettings", "RenderedFrame", "ScenarioRenderer", "SpeechSpan"]
