"""Face Mesh geometry (mediapipe's 468-point topology) shared by perception and the renderer.

Points are (u, v, z): u right and v down in pixels, z relative depth away from the viewer in
the same scale. The face's right axis runs from the person's right eye corner to the left one,
its down axis from forehead to chin, and the facing direction is down × right (out of the
face); under weak perspective this is the head's facing direction in the camera optical frame.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
from numpy.typing import NDArray

# mediapipe Face Mesh indices
UPPER_LIP, LOWER_LIP, MOUTH_LEFT, MOUTH_RIGHT = 13, 14, 308, 78
RIGHT_EYE_OUTER, LEFT_EYE_OUTER = 33, 263  # the person's own right/left
FOREHEAD, CHIN = 10, 152
# Raw pitch (down) of the forehead-chin normal on faces looking into the camera: 10.9° on
# scikit-image's astronaut portrait, 5.6° on matplotlib's Grace Hopper portrait; their mean
# is taken off every reading.
FRONTAL_PITCH_DEG = 8.3


def mouth_openness(points: NDArray[np.float64]) -> float:
    """Inner-lip gap divided by mouth width (scale-free)."""
    gap = float(np.linalg.norm(points[UPPER_LIP, :2] - points[LOWER_LIP, :2]))
    width = float(np.linalg.norm(points[MOUTH_LEFT, :2] - points[MOUTH_RIGHT, :2]))
    return gap / width if width > 1e-6 else 0.0


def facing_direction(points: NDArray[np.float64], pitch_offset_deg: float = FRONTAL_PITCH_DEG) -> NDArray[np.float64]:
    """Unit vector out of the face in the crop's frame ((0, 0, -1) faces the camera).

    The forehead→chin axis leans forward at the chin, so the raw normal of a face looking
    straight at the camera points down by a few degrees; it is tilted up by
    ``pitch_offset_deg`` about the face's right axis.
    """
    right = points[LEFT_EYE_OUTER] - points[RIGHT_EYE_OUTER]
    down = points[CHIN] - points[FOREHEAD]
    out = np.cross(down, right)
    n = float(np.linalg.norm(out))
    if n <= 1e-9:
        return np.array([0.0, 0.0, -1.0])
    out = out / n
    k = right / max(float(np.linalg.norm(right)), 1e-9)
    a = -math.radians(pitch_offset_deg)
    out = out * math.cos(a) + np.cross(k, out) * math.sin(a) + k * float(k @ out) * (1.0 - math.cos(a))
    return cast(NDArray[np.float64], out / max(float(np.linalg.norm(out)), 1e-9))


def head_angles(facing_cam: NDArray[np.float64]) -> tuple[float, float]:
    """(yaw, pitch) of the facing direction relative to 'facing the camera', radians.

    Yaw is positive when the face turns towards image left (the person's right); pitch is
    positive DOWN, as everywhere in RGS.
    """
    x, y, z = (float(v) for v in facing_cam)
    return math.atan2(-x, -z), math.atan2(y, math.hypot(x, z))
