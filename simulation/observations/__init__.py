"""Observation-level simulator: a scenario becomes the SceneObservations perception would publish.

Each cycle yields what the perception service sends at the end of its window: the marked
candidates of the final frame (people with face and body boxes, objects), the events of the
window (entered, left, waving, pointing, looking, speaking) and the transcript. Geometry is
real: 3-D positions (base frame) are projected with the robot's camera model, so a person
outside the field of view is not a candidate. Marks are re-assigned every cycle, as Set-of-Mark
does; track ids are stable (unless the tracker switches, one of the noise sources).

Noise (``NoiseConfig``) is seeded and documented field by field; ``NoiseConfig.preset`` gives
``none``, ``default``, ``heavy`` and ``perception``. The simulator also keeps the ground truth,
the scenario id behind each track, so an evaluation can score the chosen track.

The parts: ``noise`` (the configuration and presets), ``draws`` (the seeded random streams),
``camera`` (projection and boxes), ``tracks`` (the tracker and the ground truth), ``labels``
(perception-style labels), ``detections`` (what is detected, and its candidates), ``events``
(entrances, exits, actions), ``speech`` (speaker, ASR errors, speech timing) and ``simulator``
(the cycle loop and the observation).
"""

from simulation.observations.draws import scenario_seed
from simulation.observations.noise import NOISE_PRESETS, NoiseConfig
from simulation.observations.simulator import SimCycle, Simulator, simulate

__all__ = ["NOISE_PRESETS", "NoiseConfig", "SimCycle", "Simulator", "scenario_seed", "simulate"]
