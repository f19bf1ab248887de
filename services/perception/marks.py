"""Set-of-Mark drawing: one integer mark per instance, placed so labels never overlap.

Each instance's mark sits at the most interior point of its ``core`` (a person's head and
chest on their mask), else of its mask (the maximum of the distance transform: the point
farthest from the border, inside even for concave masks; among near-ties, the one nearest
the centroid). Labels are placed greedily: at the anchor if free, otherwise at the nearest
free spot on rings around it whose centre is still on the instance's own mask, and only
when there is none, anywhere on the rings (a leader line then joins label and anchor). A
label never overlaps another label and stays inside the image; it avoids covering another
instance's anchor where it can. ``draw_marks`` returns where every label went
(``PlacedMark.centre``: where the digit is drawn). Each
mark's colour is the palette colour (distinct, saturated) that differs most from the
instance's own pixels, one colour per mark while the palette lasts; the text is black or
white by luminance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.perception.models.base import Box

Rect = tuple[int, int, int, int]  # x0, y0, x1, y1 (x1, y1 exclusive)

# distinct, saturated colours (RGB), in an order where neighbours differ strongly
PALETTE: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
    (0, 128, 128),
    (170, 110, 40),
    (128, 0, 0),
    (170, 255, 195),
    (128, 128, 0),
    (0, 0, 128),
)


@dataclass
class MarkInstance:
    """What to mark: the integer, the instance's mask (or just its box), and optionally the
    part of the mask the mark should sit on (``core``)."""

    mark: int
    box: Box
    mask: np.ndarray | None = None
    core: np.ndarray | None = None


@dataclass
class PlacedMark:
    mark: int
    anchor: tuple[int, int]  # the core's (else the mask's) most interior point (u, v)
    rect: Rect  # the label's rectangle
    colour: tuple[int, int, int]

    @property
    def centre(self) -> tuple[int, int]:
        """Where the digit is drawn: the label's centre."""
        return (self.rect[0] + self.rect[2]) // 2, (self.rect[1] + self.rect[3]) // 2


def contrasting_colours(rgb: np.ndarray, instances: list[MarkInstance]) -> dict[int, tuple[int, int, int]]:
    """A palette colour per mark that stands out from the instance's own pixels.

    Colours not yet used by another mark are preferred; among them the one farthest (RGB
    distance) from the instance's mean colour wins.
    """
    out: dict[int, tuple[int, int, int]] = {}
    palette = np.array(PALETTE, dtype=np.float64)
    for inst in instances:
        if inst.mask is not None and inst.mask.any():
            mean = rgb[inst.mask][::7].reshape(-1, 3).mean(axis=0)
        else:
            x0, y0, x1, y1 = (int(v) for v in inst.box)
            patch = rgb[max(0, y0) : max(1, y1), max(0, x0) : max(1, x1)].reshape(-1, 3)
            mean = patch.mean(axis=0) if len(patch) else np.zeros(3)
        distance = np.linalg.norm(palette - mean, axis=1)
        used = set(out.values())
        free = [i for i, c in enumerate(PALETTE) if c not in used] or list(range(len(PALETTE)))
        out[inst.mark] = PALETTE[max(free, key=lambda i: distance[i])]
    return out


def text_colour(background: tuple[int, int, int]) -> tuple[int, int, int]:
    """Black on light colours, white on dark ones (relative luminance, sRGB weights)."""
    r, g, b = background
    return (0, 0, 0) if 0.2126 * r + 0.7152 * g + 0.0722 * b > 140 else (255, 255, 255)


def interior_point(mask: np.ndarray | None, box: Box) -> tuple[int, int]:
    """The point of ``mask`` farthest from its border (the box centre without a mask)."""
    import cv2

    if mask is None or not mask.any():
        return int((box[0] + box[2]) / 2), int((box[1] + box[3]) / 2)
    padded = np.pad(mask.astype(np.uint8), 1)  # the image border counts as outside
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]
    ys, xs = np.nonzero(dist >= dist.max() - 0.5)  # ties (a long bar has a ridge): the one nearest the centroid
    my, mx = np.nonzero(mask)
    k = int(np.argmin((xs - mx.mean()) ** 2 + (ys - my.mean()) ** 2))
    return int(xs[k]), int(ys[k])


def overlaps(a: Rect, b: Rect) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _contains(rect: Rect, point: tuple[int, int]) -> bool:
    return rect[0] <= point[0] < rect[2] and rect[1] <= point[1] < rect[3]


def _candidates(anchor: tuple[int, int], size: tuple[int, int], width: int, height: int, step: int):
    """Label rectangles centred on the anchor, then on rings of growing radius around it."""
    w, h = size
    yield (anchor[0] - w // 2, anchor[1] - h // 2)
    for ring in range(1, max(width, height) // step + 1):
        r = ring * step
        n = max(8, int(2 * math.pi * r / step))
        for k in range(n):
            a = 2 * math.pi * k / n
            yield (int(anchor[0] + r * math.cos(a)) - w // 2, int(anchor[1] + r * math.sin(a)) - h // 2)


def place_labels(
    anchors: list[tuple[int, int]],
    sizes: list[tuple[int, int]],
    width: int,
    height: int,
    step: int = 6,
    regions: list[np.ndarray | None] | None = None,
    max_radius: int | None = None,
) -> list[Rect]:
    """Non-overlapping label rectangles inside the image, each as near its anchor as possible.

    With ``regions`` (a boolean mask per label, or None), a spot whose centre lies on the
    label's own region is taken first (searched out to ``max_radius``, default a tenth of the
    image's larger side), so a label pushed off its anchor stays on its own instance; only
    when none is free is the nearest free spot anywhere taken. Raises ValueError only if a
    label cannot fit in the image at all.
    """
    placed: list[Rect] = []
    radius = max_radius if max_radius is not None else max(width, height) // 10
    for i, (anchor, (w, h)) in enumerate(zip(anchors, sizes)):
        if w > width or h > height:
            raise ValueError(f"label {w}x{h} does not fit a {width}x{height} image")
        others = [a for j, a in enumerate(anchors) if j != i]
        region = regions[i] if regions is not None else None
        fallback: Rect | None = None
        chosen: Rect | None = None
        if region is not None and region.any():
            chosen = _on_region(anchor, (w, h), width, height, step, radius, region, placed, others)
        if chosen is None:
            for x, y in _candidates(anchor, (w, h), width, height, step):
                x, y = min(max(x, 0), width - w), min(max(y, 0), height - h)
                rect = (x, y, x + w, y + h)
                if any(overlaps(rect, p) for p in placed):
                    continue
                if not any(_contains(rect, o) for o in others):
                    chosen = rect
                    break
                fallback = fallback or rect
        chosen = chosen or fallback or _scan(placed, (w, h), width, height)
        placed.append(chosen)
    return placed


def _on_region(
    anchor: tuple[int, int],
    size: tuple[int, int],
    width: int,
    height: int,
    step: int,
    radius: int,
    region: np.ndarray,
    placed: list[Rect],
    others: list[tuple[int, int]],
) -> Rect | None:
    """The nearest free label spot within ``radius`` whose centre is on ``region`` (one not
    covering another anchor preferred)."""
    w, h = size
    fallback: Rect | None = None
    for x, y in _candidates(anchor, size, width, height, max(2, step // 2)):
        if math.hypot(x + w // 2 - anchor[0], y + h // 2 - anchor[1]) > radius + step:
            break
        x, y = min(max(x, 0), width - w), min(max(y, 0), height - h)
        rect = (x, y, x + w, y + h)
        cx, cy = (rect[0] + rect[2]) // 2, (rect[1] + rect[3]) // 2
        if not region[cy, cx] or any(overlaps(rect, p) for p in placed):
            continue
        if not any(_contains(rect, o) for o in others):
            return rect
        fallback = fallback or rect
    return fallback


def _scan(placed: list[Rect], size: tuple[int, int], width: int, height: int) -> Rect:
    """Any free rectangle of ``size`` (row by row); the image is very crowded if we get here."""
    w, h = size
    for y in range(0, height - h + 1, 2):
        for x in range(0, width - w + 1, 2):
            rect = (x, y, x + w, y + h)
            if not any(overlaps(rect, p) for p in placed):
                return rect
    raise ValueError("no free room left in the image for another label")


def label_size(mark: int, font_scale: float, thickness: int, pad: int) -> tuple[int, int]:
    import cv2

    (tw, th), base = cv2.getTextSize(str(mark), cv2.FONT_HERSHEY_SIMPLEX, font_scale, thickness)
    return tw + 2 * pad, th + base + 2 * pad


def draw_marks(
    rgb: np.ndarray, instances: list[MarkInstance], alpha: float = 0.35
) -> tuple[np.ndarray, list[PlacedMark]]:
    """The Set-of-Mark image (RGB, a copy) and where each mark and label went."""
    import cv2

    h, w = rgb.shape[:2]
    font_scale = max(0.4, min(w, h) / 800.0)
    thickness = max(1, int(round(font_scale * 2)))
    pad = max(2, int(round(3 * font_scale)))
    out = rgb.copy()
    colours = contrasting_colours(rgb, instances)
    _fill_masks(out, instances, colours, alpha)
    anchors = [interior_point(i.core if i.core is not None and i.core.any() else i.mask, i.box) for i in instances]
    sizes = [label_size(i.mark, font_scale, thickness, pad) for i in instances]
    regions = [i.mask if i.mask is not None and i.mask.any() else None for i in instances]
    rects = place_labels(anchors, sizes, w, h, step=max(4, sizes[0][1] // 2) if sizes else 6, regions=regions)
    placed = []
    for inst, anchor_pt, rect in zip(instances, anchors, rects):
        colour = colours[inst.mark]
        if not _contains(rect, anchor_pt):
            cv2.line(out, anchor_pt, _nearest_on_rect(rect, anchor_pt), colour, max(1, thickness - 1), cv2.LINE_AA)
            cv2.circle(out, anchor_pt, thickness + 1, colour, -1, cv2.LINE_AA)
        cv2.rectangle(out, (rect[0], rect[1]), (rect[2] - 1, rect[3] - 1), colour, -1)
        cv2.rectangle(out, (rect[0], rect[1]), (rect[2] - 1, rect[3] - 1), text_colour(colour), 1)
        base = rect[3] - pad - cv2.getTextSize(str(inst.mark), cv2.FONT_HERSHEY_SIMPLEX, font_scale, thickness)[1]
        cv2.putText(
            out,
            str(inst.mark),
            (rect[0] + pad, base),
            cv2.FONT_HERSHEY_SIMPLEX,
            font_scale,
            text_colour(colour),
            thickness,
            cv2.LINE_AA,
        )
        placed.append(PlacedMark(inst.mark, anchor_pt, rect, colour))
    return out, placed


def _fill_masks(
    out: np.ndarray, instances: list[MarkInstance], colours: dict[int, tuple[int, int, int]], alpha: float
) -> None:
    import cv2

    for inst in instances:
        colour = colours[inst.mark]
        if inst.mask is not None and inst.mask.any():
            region = inst.mask
            out[region] = ((1 - alpha) * out[region] + alpha * np.array(colour)).astype(np.uint8)
            contours, _ = cv2.findContours(inst.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(out, contours, -1, colour, 2, cv2.LINE_AA)
        else:
            x0, y0, x1, y1 = (int(round(v)) for v in inst.box)
            cv2.rectangle(out, (x0, y0), (x1, y1), colour, 2)


def _nearest_on_rect(rect: Rect, point: tuple[int, int]) -> tuple[int, int]:
    return min(max(point[0], rect[0]), rect[2] - 1), min(max(point[1], rect[1]), rect[3] - 1)
