"""Head turns inside a face photo: a 3-D face mesh rotated and the photo warped with it.

A person photo faces the camera. To show the head turned (yaw) or tilted (pitch), the
photo's own mediapipe Face Mesh (468 points, x right, y down in pixels, z away from the
viewer in the same scale) is rotated in 3-D about a point behind the face (the neck axis),
together with a shell of points around the head outline (hair, ears) that turns with it,
while an outer ring (shoulders, background) stays; the photo is then warped triangle by
triangle (Delaunay on the resting points) onto the rotated points, far triangles first, so
the near cheek covers the far one. A face-landmark model run on the result reads a head
turned by about the requested angles (see ``docs/perception-capture.md`` for measured
figures). Mediapipe's relative depth is shallower than a real head's, so the mesh depth is
stretched by ``DEPTH_GAIN`` before rotating (with the mesh as given, the model read back
only ~60% of the yaw).

Directions are in the sprite's view frame: x image right, y image down, z away from the
viewer; a facing direction (0, 0, -1) looks straight back along the viewing ray.
"""

from __future__ import annotations

import math

import numpy as np

DEPTH_GAIN = 1.5  # mesh depth stretch (see module doc)
SHELL_SCALE = 1.7  # head outline points at this multiple of the face mesh's extent, turning with it
RING_SCALE = 3.0  # fixed points at this multiple: the warp fades out between shell and ring


def measure_mesh(rgb: np.ndarray) -> np.ndarray | None:
    """Face Mesh of the most prominent face of a photo: (468, 3) pixels (z scaled like x), or None."""
    from common.optional import load_mediapipe

    mp = load_mediapipe()

    h, w = rgb.shape[:2]
    with mp.solutions.face_mesh.FaceMesh(static_image_mode=True, max_num_faces=1, refine_landmarks=False) as fm:
        result = fm.process(np.ascontiguousarray(rgb))
    if not result.multi_face_landmarks:
        return None
    pts = np.array([(p.x * w, p.y * h, p.z * w) for p in result.multi_face_landmarks[0].landmark], dtype=np.float64)
    return np.round(pts, 2)  # rounded: the same bytes on every run


def facing_of(mesh: np.ndarray) -> np.ndarray:
    """Facing direction of a mesh, read as the perception landmarks read it."""
    from common.facemesh import facing_direction

    return facing_direction(mesh)


def rotation(yaw: float, pitch: float) -> np.ndarray:
    """R = Ry(yaw)·Rx(pitch) in the view frame; R @ (0, 0, -1) is the facing of (yaw, pitch).

    Yaw > 0 turns the face towards image left, pitch > 0 tilts it down (as everywhere in RGS).
    """
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    return ry @ rx


def angles_of(facing: np.ndarray) -> tuple[float, float]:
    """(yaw, pitch) with rotation(yaw, pitch) @ (0, 0, -1) = facing (unit, view frame)."""
    f = np.asarray(facing, dtype=np.float64)
    return math.atan2(-f[0], -f[2]), math.asin(max(-1.0, min(1.0, float(f[1]))))


def _control_points(mesh: np.ndarray, yaw: float, pitch: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(resting 2-D points, turned 2-D points, turned depth) of mesh, shell and fixed ring."""
    pts = mesh.copy()
    pts[:, 2] *= DEPTH_GAIN
    R = rotation(yaw, pitch) @ rotation(*angles_of(facing_of(mesh))).T  # from the photo's own pose
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    c2, size = (lo + hi) / 2, hi - lo
    centre = np.array([c2[0], c2[1] + 0.15 * size[1], pts[:, 2].mean() + 0.55 * size[0]])
    turned = (pts - centre) @ R.T + centre
    ang = np.linspace(0.0, 2 * math.pi, 48, endpoint=False)
    half = 0.5 * size
    shell = np.stack(
        [
            c2[0] + SHELL_SCALE * half[0] * np.cos(ang),
            c2[1] - 0.1 * size[1] + SHELL_SCALE * half[1] * np.sin(ang),
            np.full(len(ang), centre[2] - 0.25 * size[0]),
        ],
        axis=1,
    )
    shell_t = (shell - centre) @ R.T + centre
    jaw = np.sin(ang) > 0.5  # the lower shell (jaw, neck) follows only partly
    shell_t[jaw] = shell[jaw] + 0.3 * (shell_t[jaw] - shell[jaw])
    ring = np.stack([c2[0] + RING_SCALE * half[0] * np.cos(ang), c2[1] + RING_SCALE * half[1] * np.sin(ang)], axis=1)
    src = np.vstack([pts[:, :2], shell[:, :2], ring])
    dst = np.vstack([turned[:, :2], shell_t[:, :2], ring])
    depth = np.concatenate([turned[:, 2], shell_t[:, 2], np.full(len(ring), np.inf)])
    return src, dst, depth


def _delaunay(src: np.ndarray) -> np.ndarray:
    from scipy.spatial import Delaunay

    return Delaunay(src).simplices


def region_of(mesh: np.ndarray, shape: tuple[int, int]) -> tuple[slice, slice]:
    """The image region a head warp of ``mesh`` can change (inside the fixed ring)."""
    lo, hi = mesh[:, :2].min(axis=0), mesh[:, :2].max(axis=0)
    c, half = (lo + hi) / 2, RING_SCALE * (hi - lo) / 2
    y0, y1 = int(max(0, c[1] - half[1])), int(min(shape[0], c[1] + half[1] + 1))
    x0, x1 = int(max(0, c[0] - half[0])), int(min(shape[1], c[0] + half[0] + 1))
    return slice(y0, y1), slice(x0, x1)


def turn_head(rgb: np.ndarray, mesh: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    """A copy of ``rgb`` with the head of ``mesh`` turned to (yaw, pitch) radians (view frame)."""
    import cv2

    if abs(yaw) < 1e-3 and abs(pitch) < 1e-3:
        return rgb
    src, dst, depth = _control_points(mesh, yaw, pitch)
    tris = _delaunay(src)
    out = rgb.copy()
    h, w = rgb.shape[:2]
    for t in tris[np.argsort(-depth[tris].mean(axis=1))]:  # far first
        s3, d3 = src[t].astype(np.float32), dst[t].astype(np.float32)
        if _signed_area(s3) * _signed_area(d3) <= 0:
            continue  # folded over: a hidden part of the face
        x0, y0 = np.floor(d3.min(axis=0)).astype(int)
        x1, y1 = np.ceil(d3.max(axis=0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 <= x0 or y1 <= y0:
            continue
        M = cv2.getAffineTransform((d3 - [x0, y0]).astype(np.float32), s3)
        patch = cv2.warpAffine(
            rgb, M, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REFLECT
        )
        inside = np.zeros((y1 - y0, x1 - x0), np.uint8)
        cv2.fillConvexPoly(inside, np.round(d3 - [x0, y0]).astype(np.int32), 1)
        sel = inside.astype(bool)
        out[y0:y1, x0:x1][sel] = patch[sel]
    return out


def _signed_area(p: np.ndarray) -> float:
    return float((p[1, 0] - p[0, 0]) * (p[2, 1] - p[0, 1]) - (p[2, 0] - p[0, 0]) * (p[1, 1] - p[0, 1]))
