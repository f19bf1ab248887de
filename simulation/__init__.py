"""Simulation: the stand-ins for the world that capture, evaluation, benchmarks and the demo share.

- ``simulation.render``: a scenario rendered as colour, depth and audio streams (sensor level),
  which the real perception models process;
- ``simulation.observations``: a scenario turned into per-cycle SceneObservations with
  realistic perception noise (observation level), for reasoner evaluation;
- ``simulation.marked``: the schematic Set-of-Mark picture of a simulated scene;
- ``SUITE_DIR`` (the public H1–H4 suite, written by ``simulation.suite_gen``) and
  ``DEMO_SCENARIO`` (the bundled demo scene) are package data.

It depends on ``common`` only, never on a service.
"""

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
SUITE_DIR = PACKAGE_DIR / "suite"
DEMO_SCENARIO = PACKAGE_DIR / "scenarios" / "demo.yaml"

__all__ = ["DEMO_SCENARIO", "PACKAGE_DIR", "SUITE_DIR"]
