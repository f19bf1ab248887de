"""Perception test fixtures: real frames (scikit-image photographs, ray-cast depth) and
models loaded once per module (mediapipe graphs take a second to build)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest


@pytest.fixture(scope="session")
def sample():
    from services.perception.samples import render_sample

    return render_sample()


@pytest.fixture(scope="session")
def astronaut_640():
    """scikit-image's astronaut photograph letterboxed into 640×480 (RGB)."""
    from skimage import data

    photo = cv2.resize(data.astronaut(), (480, 480), interpolation=cv2.INTER_AREA)
    frame = np.full((480, 640, 3), 40, dtype=np.uint8)
    frame[:, 80:560] = photo
    return frame
