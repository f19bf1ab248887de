"""Sprites cut out of photographs that ship inside scikit-image, plus simple drawn objects.

People come from ``skimage.data.astronaut()`` (one real person, face and upper body); the
cup from ``skimage.data.coffee()`` (a real red espresso cup on its saucer). Each photo is
cut out once per process with GrabCut seeded from hand-placed polygons (deterministic: the
OpenCV RNG is seeded). Annotations in photo pixels (face centre, mouth, shoulders) were
measured with MediaPipe face mesh and pose on the photo and are stored here as numbers.
Books, bottles, balls and boxes are drawn: a colour from the label, shaded, with a real
photographic texture (scikit-image's brick/gravel images) for grain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

Px = tuple[float, float]

COLORS: dict[str, tuple[int, int, int]] = {
    "red": (200, 30, 35),
    "green": (40, 150, 60),
    "blue": (35, 70, 190),
    "yellow": (230, 200, 40),
    "orange": (235, 120, 30),
    "purple": (120, 50, 150),
    "pink": (230, 120, 170),
    "white": (235, 235, 230),
    "black": (30, 30, 32),
    "brown": (120, 75, 40),
    "grey": (128, 128, 128),
    "gray": (128, 128, 128),
}
INTEROCULAR_M = 0.063


@dataclass(frozen=True)
class Sprite:
    """An RGBA cut-out. ``anchor_px`` is the sprite pixel placed at the entity's 3-D position."""

    rgb: np.ndarray  # (h, w, 3) uint8
    alpha: np.ndarray  # (h, w) float32 in [0, 1]
    anchor_px: Px
    metres_per_px: float
    mouth_px: Px | None = None
    mouth_width_px: float = 0.0
    shoulders_px: dict[str, Px] = field(default_factory=dict)  # "image_left" / "image_right"
    skin_rgb: tuple[int, int, int] = (224, 172, 140)
    sleeve_rgb: tuple[int, int, int] = (200, 90, 40)
    sleeve_texture: np.ndarray | None = None  # (h, w, 3) uint8 photo patch of a sleeve: along the arm × across
    mesh: np.ndarray | None = None  # (468, 3) face mesh of the photo (render/head.py), None if not found

    @property
    def size_px(self) -> tuple[int, int]:
        return self.rgb.shape[1], self.rgb.shape[0]


def _grabcut(img: np.ndarray, probable: list[np.ndarray], sure: list[np.ndarray], scale: float = 0.5) -> np.ndarray:
    """Soft foreground mask (float32 0..1) by GrabCut at ``scale``, seeded from polygons."""
    import cv2

    small = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    mask = np.full(small.shape[:2], cv2.GC_BGD, np.uint8)
    for poly in probable:
        cv2.fillPoly(mask, [(poly * scale).astype(np.int32)], cv2.GC_PR_FGD)
    for poly in sure:
        cv2.fillPoly(mask, [(poly * scale).astype(np.int32)], cv2.GC_FGD)
    cv2.setRNGSeed(0)
    bg, fg = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.grabCut(np.ascontiguousarray(small[:, :, ::-1]), mask, None, bg, fg, 4, cv2.GC_INIT_WITH_MASK)
    hard = ((mask == cv2.GC_FGD) | (mask == cv2.GC_PR_FGD)).astype(np.float32)
    soft = cv2.GaussianBlur(cv2.resize(hard, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR), (5, 5), 0)
    return np.clip(soft, 0.0, 1.0)


@lru_cache(maxsize=1)
def _astronaut() -> tuple[np.ndarray, np.ndarray]:
    from skimage import data

    img = data.astronaut()[:430, :372].copy()
    probable = [
        np.array(
            [
                (150, 20),
                (290, 20),
                (300, 140),
                (350, 230),
                (365, 330),
                (365, 430),
                (20, 430),
                (30, 300),
                (100, 230),
                (150, 150),
            ],
            float,
        )
    ]
    sure = [
        np.array([(180, 60), (270, 60), (270, 170), (230, 200), (180, 170)], float),
        np.array([(120, 260), (320, 270), (330, 420), (60, 420)], float),
    ]
    alpha = _grabcut(img, probable, sure)
    return _extend_down(img, alpha, 300)


def _extend_down(img: np.ndarray, alpha: np.ndarray, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """Lengthen a cut-out body by stretching its bottom 24 rows down by ``rows`` (to sit below a table)."""
    import cv2

    w = img.shape[1]
    tail_rgb = cv2.resize(img[-24:], (w, rows), interpolation=cv2.INTER_LINEAR)
    tail_alpha = cv2.resize(alpha[-24:], (w, rows), interpolation=cv2.INTER_LINEAR)
    return np.concatenate([img, tail_rgb]), np.concatenate([alpha, tail_alpha])


@lru_cache(maxsize=1)
def _coffee() -> tuple[np.ndarray, np.ndarray]:
    import cv2
    from skimage import data

    img = data.coffee()
    probable = [cv2.ellipse2Poly((265, 215), (200, 165), 0, 0, 360, 10).astype(float)]
    sure = [
        cv2.ellipse2Poly((270, 130), (90, 90), 0, 0, 360, 10).astype(float),
        cv2.ellipse2Poly((265, 300), (120, 40), 0, 0, 360, 10).astype(float),
    ]
    alpha = _grabcut(img, probable, sure)
    ys, xs = np.nonzero(alpha > 0.5)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    return img[y0:y1, x0:x1].copy(), alpha[y0:y1, x0:x1].copy()


def _hue_shift(rgb: np.ndarray, select: np.ndarray, target: tuple[int, int, int]) -> np.ndarray:
    """Give the selected pixels the hue (and, for greys, the saturation) of ``target``."""
    import cv2

    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).astype(np.int32)
    t = cv2.cvtColor(np.uint8([[target]]), cv2.COLOR_RGB2HSV)[0, 0].astype(np.int32)
    hsv[..., 0] = np.where(select, t[0], hsv[..., 0])
    if t[1] < 60:  # white, grey, black targets: desaturate, move the value towards the target
        hsv[..., 1] = np.where(select, hsv[..., 1] * t[1] // 255, hsv[..., 1])
        hsv[..., 2] = np.where(select, (hsv[..., 2] + t[2]) // 2, hsv[..., 2])
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)


SUIT_VARIANTS: tuple[tuple[int, int, int] | None, ...] = (None, (40, 80, 200), (40, 150, 70), (130, 60, 160))


@lru_cache(maxsize=8)
def person_sprite(variant: int = 0) -> Sprite:
    """The astronaut; odd variants are mirrored, and variants differ by suit colour."""
    import cv2

    img, alpha = _astronaut()
    suit = SUIT_VARIANTS[variant % len(SUIT_VARIANTS)]
    if suit is not None:
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
        rows = np.arange(img.shape[0])[:, None] > 190
        select = rows & (hsv[..., 1] > 110) & ((hsv[..., 0] < 20) | (hsv[..., 0] > 170))
        img = _hue_shift(img, select, suit)
    face, mouth = (225.6, 119.7), (223.3, 146.2)
    shoulders = {"image_left": (113.0, 240.0), "image_right": (306.0, 257.0)}
    sleeve = tuple(int(c) for c in img[300, 60])
    sleeve_texture = np.ascontiguousarray(img[290:420, 40:110])  # the suit's sleeve at the photo's left
    skin = tuple(int(c) for c in np.median(img[128:142, 182:198].reshape(-1, 3), axis=0))  # a cheek
    if variant % 2 == 1:
        w = img.shape[1]
        img, alpha = img[:, ::-1].copy(), alpha[:, ::-1].copy()
        face, mouth = (w - 1 - face[0], face[1]), (w - 1 - mouth[0], mouth[1])
        shoulders = {"image_left": (w - 1 - 306.0, 257.0), "image_right": (w - 1 - 113.0, 240.0)}
    from simulation.render.head import measure_mesh

    return Sprite(
        rgb=img,
        alpha=alpha,
        anchor_px=face,
        metres_per_px=INTEROCULAR_M / 62.1,
        mouth_px=mouth,
        mouth_width_px=44.1,
        shoulders_px=shoulders,
        skin_rgb=skin,
        sleeve_rgb=sleeve,  # type: ignore[arg-type]
        sleeve_texture=sleeve_texture,
        mesh=measure_mesh(img),
    )


def color_of(label: str, hint: str | None, default: str) -> tuple[int, int, int]:
    """RGB of the first colour word in the hint, else in the label, else ``default``."""
    for text in (hint or "", label):
        for word in text.lower().replace("-", " ").split():
            if word in COLORS:
                return COLORS[word]
    return COLORS[default]


def _texture(shape: tuple[int, int], which: str = "brick") -> np.ndarray:
    """A real photographic grain (scikit-image texture) scaled to 0.85..1.15."""
    import cv2
    from skimage import data

    tex = getattr(data, which)().astype(np.float32)
    tex = cv2.resize(tex, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    tex = (tex - tex.mean()) / (tex.std() + 1e-6)
    return np.clip(1.0 + 0.05 * tex, 0.85, 1.15)


def _finish(rgb_float: np.ndarray, alpha: np.ndarray, size_m: float) -> Sprite:
    """An object sprite whose anchor is the median of its opaque pixels, so the object's
    position is where a robust (median) 3-D anchor over its mask lands."""
    h, w = alpha.shape
    ys, xs = np.nonzero(alpha >= 0.5)
    anchor = (float(np.median(xs)), float(np.median(ys))) if len(xs) else ((w - 1) / 2.0, (h - 1) / 2.0)
    return Sprite(
        rgb=np.clip(rgb_float, 0, 255).astype(np.uint8),
        alpha=alpha.astype(np.float32),
        anchor_px=anchor,
        metres_per_px=size_m / max(h, w),
    )


def _cup(color: tuple[int, int, int] | None, size_m: float) -> Sprite:
    import cv2

    img, alpha = _coffee()
    if color is not None and color != COLORS["red"]:
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
        select = (hsv[..., 1] > 120) & ((hsv[..., 0] < 12) | (hsv[..., 0] > 165)) & (alpha > 0.5)
        img = _hue_shift(img, select, color)
    return _finish(img.astype(np.float32), alpha, size_m)


def _box_like(color: tuple[int, int, int], size_m: float, w: int, h: int, texture: str) -> Sprite:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    shade = 1.0 - 0.25 * (xx / w) - 0.1 * (yy / h)
    rgb = np.asarray(color, np.float32)[None, None] * (shade * _texture((h, w), texture))[..., None]
    rgb[:, : max(2, w // 12)] *= 0.7  # darker edge
    return _finish(rgb, np.ones((h, w), np.float32), size_m)


def _book(color: tuple[int, int, int], size_m: float) -> Sprite:
    sprite = _box_like(color, size_m, 150, 200, "brick")
    rgb = sprite.rgb.astype(np.float32)
    rgb[:, -14:] = (235, 230, 215)  # page edges
    rgb[:, -14:] *= _texture((200, 14), "gravel")[..., None]
    return _finish(rgb, sprite.alpha, size_m)


def _bottle(color: tuple[int, int, int], size_m: float) -> Sprite:
    import cv2

    w, h = 70, 220
    alpha = np.zeros((h, w), np.float32)
    cv2.rectangle(alpha, (0, 70), (w - 1, h - 1), 1.0, -1)
    cv2.ellipse(alpha, (w // 2, 70), (w // 2, 30), 0, 180, 360, 1.0, -1)
    cv2.rectangle(alpha, (w // 2 - 12, 0), (w // 2 + 12, 60), 1.0, -1)
    xx = np.linspace(-1, 1, w, dtype=np.float32)[None, :].repeat(h, 0)
    shade = 0.75 + 0.35 * np.exp(-((xx + 0.4) ** 2) / 0.05)
    rgb = np.asarray(color, np.float32)[None, None] * (shade * _texture((h, w), "gravel"))[..., None]
    return _finish(rgb, cv2.GaussianBlur(alpha, (3, 3), 0), size_m)


def _ball(color: tuple[int, int, int], size_m: float) -> Sprite:
    n = 160
    yy, xx = (np.mgrid[0:n, 0:n].astype(np.float32) - (n - 1) / 2) / (n / 2)
    r2 = xx * xx + yy * yy
    alpha = np.clip((1.0 - r2) * 20.0, 0.0, 1.0)
    shade = np.sqrt(np.clip(1.0 - r2, 0, 1)) * 0.7 + 0.3 - 0.2 * (xx + yy)
    rgb = np.asarray(color, np.float32)[None, None] * (shade * _texture((n, n), "gravel"))[..., None]
    return _finish(rgb, alpha, size_m)


def _box(color: tuple[int, int, int], size_m: float) -> Sprite:
    return _box_like(color, size_m, 180, 160, "brick")


# label keyword → (builder, default colour); the first keyword found in the label wins
OBJECT_SHAPES: dict[str, tuple[Callable[..., Sprite], str]] = {
    "cup": (_cup, "red"),
    "mug": (_cup, "red"),
    "coffee": (_cup, "red"),
    "espresso": (_cup, "red"),
    "glass": (_cup, "white"),
    "book": (_book, "blue"),
    "notebook": (_book, "green"),
    "bottle": (_bottle, "green"),
    "ball": (_ball, "orange"),
    "apple": (_ball, "red"),
    "orange": (_ball, "orange"),
    "box": (_box, "brown"),
    "block": (_box, "yellow"),
    "cube": (_box, "yellow"),
    "phone": (_box, "black"),
}


@lru_cache(maxsize=64)
def object_sprite(label: str, color: str | None, size_m: float) -> Sprite:
    """A sprite for an object label ('red cup', 'blue book'...); unknown kinds are boxes."""
    words = label.lower().replace("-", " ").split()
    builder, default = next((OBJECT_SHAPES[w] for w in reversed(words) if w in OBJECT_SHAPES), (_box, "grey"))
    rgb = color_of(label, color, default)
    if builder is _cup and not any(w in COLORS for w in [*words, *(color or "").lower().split()]):
        return _cup(None, size_m)
    return builder(rgb, size_m)
