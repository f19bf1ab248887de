"""A schematic mark-annotated image for simulated scenes (what a VLM sees in the visual prompt).

Real perception sends the camera's final frame with Set-of-Mark overlays; the observation-level
simulator has no pixels, so it draws the candidates' boxes, faces and marks on a plain
background. OpenCV is imported when a picture is drawn, never at import time.
"""

from __future__ import annotations

from common.messages import SceneObservation

_OBJECT_BGR = (60, 140, 220)
_PERSON_BGR = (200, 170, 120)
_FACE_BGR = (150, 200, 240)


def render_marked(scene: SceneObservation, quality: int = 70) -> bytes:
    """JPEG bytes of the candidates drawn at their boxes with their marks (image size of the scene)."""
    import cv2
    import numpy as np

    width, height = scene.image_width or 640, scene.image_height or 480
    img = np.full((height, width, 3), 235, np.uint8)
    cv2.rectangle(img, (0, int(height * 0.62)), (width, height), (205, 215, 225), -1)  # the table
    for c in sorted(scene.candidates, key=lambda c: -(c.box[2] - c.box[0]) * (c.box[3] - c.box[1])):
        x0, y0, x1, y1 = (int(v) for v in c.box)
        if c.category == "person":
            cv2.rectangle(img, (x0, y0), (x1, y1), _PERSON_BGR, -1)
            if c.face_box:
                fx0, fy0, fx1, fy1 = (int(v) for v in c.face_box)
                cv2.ellipse(
                    img,
                    ((fx0 + fx1) // 2, (fy0 + fy1) // 2),
                    (max(1, (fx1 - fx0) // 2), max(1, (fy1 - fy0) // 2)),
                    0,
                    0,
                    360,
                    _FACE_BGR,
                    -1,
                )
        else:
            cv2.rectangle(img, (x0, y0), (x1, y1), _OBJECT_BGR, -1)
        cv2.rectangle(img, (x0, y0), (x1, y1), (40, 40, 40), 1)
        _mark(img, c.mark, int(c.point_2d[0]), int(c.point_2d[1]))
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return buf.tobytes() if ok else b""


def _mark(img, mark: int, u: int, v: int) -> None:
    import cv2

    text = str(mark)
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 2)
    cv2.rectangle(img, (u - 2, v - th - 4), (u + tw + 2, v + 2), (0, 0, 0), -1)
    cv2.putText(img, text, (u, v - 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
