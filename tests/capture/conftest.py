"""Fixtures of the capture-side tests: espeak-ng speech (the wheel's library, cached) and small scenarios."""

from __future__ import annotations

import os

import numpy as np
import pytest

from common.scenario import parse_scenario
from simulation.render.voice import speech_engine

NO_ENGINE = "no speech engine: pip install espeakng-loader (or apt-get install espeak-ng)"
needs_espeak = pytest.mark.skipif(speech_engine() is None, reason=NO_ENGINE)


@pytest.fixture(scope="session", autouse=True)
def espeak_cache(tmp_path_factory: pytest.TempPathFactory):
    """One espeak cache folder per test session (not the user's home)."""
    old = os.environ.get("RGS_CACHE_DIR")
    os.environ["RGS_CACHE_DIR"] = str(tmp_path_factory.mktemp("rgs-cache"))
    yield os.environ["RGS_CACHE_DIR"]
    if old is None:
        os.environ.pop("RGS_CACHE_DIR", None)
    else:
        os.environ["RGS_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def say():
    """Speech of a text by espeak-ng, 16 kHz mono int16."""
    if speech_engine() is None:
        pytest.skip(NO_ENGINE)
    from simulation.render.voice import synthesize

    return lambda text, **kw: synthesize(text, **kw)


def noise(kind: str, n: int, dbfs: float, seed: int = 0) -> np.ndarray:
    """White, pink or brown noise as int16 at an RMS level in dBFS."""
    rng = np.random.default_rng(seed)
    spectrum = np.fft.rfft(rng.normal(0, 1, n))
    f = np.fft.rfftfreq(n, 1 / 16000)
    f[0] = f[1]
    power = {"white": 0.0, "pink": 1.0, "brown": 2.0}[kind]
    y = np.fft.irfft(spectrum / f ** (power / 2), n)
    y = y / np.std(y) * 10 ** (dbfs / 20)
    return np.clip(np.round(y * 32768), -32768, 32767).astype(np.int16)


SCENE = {
    "name": "capture-test",
    "cycles": 6,
    "cycle_s": 1.0,
    "people": [
        {"id": "alice", "head": [1.2, 0.30, 0.12]},
        {"id": "bob", "head": [1.3, -0.35, 0.14], "present_from": 2, "present_until": 5},
    ],
    "objects": [
        {"id": "cup", "label": "red cup", "position": [0.65, -0.12, -0.25], "size_m": 0.10},
        {"id": "book", "label": "blue book", "position": [0.70, 0.22, -0.24], "size_m": 0.12},
        {"id": "bottle", "label": "green bottle", "position": [0.80, 0.02, -0.22], "size_m": 0.16},
    ],
    "events": [
        {"cycle": 1, "actor": "alice", "action": "speak", "text": "look at the red cup"},
        {"cycle": 3, "actor": "alice", "action": "point", "target": "cup"},
        {"cycle": 4, "actor": "alice", "action": "look", "target": "bob"},
        {"cycle": 2, "actor": "bob", "action": "wave"},
    ],
    "expect": {"t0": 3, "target": "cup"},
}


@pytest.fixture(scope="session")
def scene():
    return parse_scenario(SCENE, "capture-test")
