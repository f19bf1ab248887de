"""What the robot's camera sees of an entity: projection with the camera model, boxes with corner jitter.

Geometry is real: 3-D positions (base frame) are projected with the robot's camera model, so
an entity outside the field of view (or too close to the lens) is not seen. People get a face
and a body box from their head position, objects a square box from their size.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np

from common.geometry import invert_transform, project, transform_points
from common.robot import RobotModel
from simulation.observations.noise import NoiseConfig

FACE_HALF_W_M = 0.08  # half width of a face box, metres
FACE_HALF_H_M = 0.11  # half height (chin to forehead)
BODY_HALF_W_M = 0.24
BODY_BELOW_M = 0.65  # body box bottom below the face centre
MIN_DEPTH_M = 0.15


@dataclass
class View:
    """An entity as the camera sees it in one cycle."""

    entity: str
    category: str
    label: str
    point_3d: tuple[float, float, float]
    pixel: tuple[float, float]
    box: tuple[float, float, float, float]
    face_box: tuple[float, float, float, float] | None
    confidence: float
    track: str = ""
    size_m: float = 0.0


class Camera:
    """The robot's fixed camera, with the box jitter of ``NoiseConfig.box_jitter_px``."""

    def __init__(self, robot: RobotModel, noise: NoiseConfig, rng: random.Random):
        self.cam = robot.camera
        self.noise = noise
        self.rng = rng
        self._T_cam_base = invert_transform(self.cam.T_base_cam())

    def person_view(self, pid: str, head: tuple[float, float, float], confidence: float) -> View | None:
        seen = self._pixel(head)
        if seen is None:
            return None
        (u, v), z = seen
        cam = self.cam
        fw, fh = cam.fx * FACE_HALF_W_M / z, cam.fy * FACE_HALF_H_M / z
        bw, bb = cam.fx * BODY_HALF_W_M / z, cam.fy * BODY_BELOW_M / z
        face = self._clip_box(u - fw, v - fh, u + fw, v + fh)
        body = self._clip_box(u - bw, v - fh, u + bw, v + bb)
        label = pid if self.noise.names_known else "person"
        return View(pid, "person", label, head, (u, v), body, face, confidence)

    def object_view(
        self, oid: str, label: str, pos: tuple[float, float, float], size_m: float, conf: float
    ) -> View | None:
        seen = self._pixel(pos)
        if seen is None:
            return None
        (u, v), z = seen
        half = self.cam.fx * size_m / 2 / z
        box = self._clip_box(u - half, v - half, u + half, v + half)
        return View(oid, "object", label, pos, (u, v), box, None, conf, size_m=size_m)

    def base_point(self, u: float, v: float, z: float) -> tuple[float, float, float]:
        """The base-frame point at pixel (u, v) and optical depth z."""
        cam = self.cam
        optical = np.array([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z])
        p = transform_points(cam.T_base_cam(), optical)
        return (float(p[0]), float(p[1]), float(p[2]))

    def _pixel(self, point: tuple[float, float, float]) -> tuple[tuple[float, float], float] | None:
        """Pixel and optical depth of a base-frame point, or None outside the image."""
        cam = self.cam
        p = transform_points(self._T_cam_base, np.asarray(point))
        if p[2] < MIN_DEPTH_M:
            return None
        u, v = project(p, cam.fx, cam.fy, cam.cx, cam.cy)
        if not (0 <= u < cam.width and 0 <= v < cam.height):
            return None
        return (float(u), float(v)), float(p[2])

    def _clip_box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[float, float, float, float]:
        cam = self.cam
        j = self.noise.box_jitter_px
        x0, x1 = sorted((x0 + self.rng.gauss(0, j), x1 + self.rng.gauss(0, j)))
        y0, y1 = sorted((y0 + self.rng.gauss(0, j), y1 + self.rng.gauss(0, j)))
        x0, x1 = min(max(x0, 0.0), cam.width - 2.0), min(max(x1, 1.0), cam.width - 1.0)
        y0, y1 = min(max(y0, 0.0), cam.height - 2.0), min(max(y1, 1.0), cam.height - 1.0)
        return (x0, y0, max(x1, x0 + 1.0), max(y1, y0 + 1.0))
