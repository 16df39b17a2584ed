"""Procedural textures for the SITL world, generated with numpy (and OpenCV drawing), seeded.

Every generator takes a ``numpy.random.Generator`` and returns an H x W x 3 ``uint8`` RGB image (MuJoCo's
texture layout).  The world (``sitl.world``) asks :func:`world_textures` for the whole set at once; the set
depends only on the texture seed, the print density and the distractor count, and is cached.

What the textures are for:

* the box outside (``box_outer_*``): brown cardboard with sparse printed labels kept away from the entrance
  (a clean band around it), so an edge detector finds the entrance as one dark quadrilateral;
* the box inside (``box_inner_*``): cardboard with dense, non-repeating printed marks (text, codes, arrows,
  stickers, scribbles).  The inner front wall (``box_inner_front``) is the richest: Part 2 of the mission
  matches SIFT features on it from 0.7-0.95 m, so every part of it around the opening differs;
* the room (floor, walls, ceiling): low-contrast paint/concrete/wood, with distractor posters and
  rectangular frames (``poster_k``) that the entrance detector must reject;
* optionally (issue 9) a *plain* inside (:func:`plain_board`: soft blotches, a few flat shapes) and dark
  *decoys of the entrance's aspect* on the room walls (:func:`decoy`, ``poster_d<k>``: prints, screens,
  shelves, picture frames), which only the face around the opening tells apart.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from companion.errors import InvalidArgument

__all__ = [
    "cardboard",
    "concrete",
    "fractal_noise",
    "painted_wall",
    "poster",
    "decoy",
    "plain_board",
    "print_marks",
    "wood",
    "world_textures",
]

_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_COMPLEX,
          cv2.FONT_HERSHEY_TRIPLEX, cv2.FONT_HERSHEY_PLAIN, cv2.FONT_HERSHEY_COMPLEX_SMALL)
_WORDS = ("FRAGILE", "THIS SIDE UP", "HANDLE WITH CARE", "KEEP DRY", "NO HOOKS", "MADE IN", "LOT",
          "BATCH", "ITEM", "QTY", "NET WT", "KG", "CAUTION", "RECYCLE", "CORRUGATED", "EDGE CRUSH",
          "BOX MAKER", "CERT", "PART NO", "REF", "SERIAL", "STACK", "MAX", "DO NOT", "OPEN HERE",
          "TOP", "FRONT", "GATE", "TEST RIG", "IIIT", "UAV LAB", "ZONE", "SECTOR", "ROW", "BIN")


def fractal_noise(rng: np.random.Generator, h: int, w: int, cells: int = 4, octaves: int = 5,
                  persistence: float = 0.55, aspect: float = 1.0) -> np.ndarray:
    """Smooth multi-octave value noise, float32 H x W, zero mean and unit standard deviation.

    ``cells`` is the number of noise cells across the image at the lowest octave; ``aspect`` > 1 stretches
    the noise along x (fibres, grain).
    """
    out = np.zeros((h, w), np.float32)
    amp = 1.0
    c = cells
    for _ in range(octaves):
        gy = max(2, int(round(c)))
        gx = max(2, int(round(c * w / h / aspect)))
        grid = rng.standard_normal((gy, gx)).astype(np.float32)
        out += amp * cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        amp *= persistence
        c *= 2
    out -= out.mean()
    std = float(out.std())
    return out / (std if std > 1e-9 else 1.0)


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0, 255).astype(np.uint8)


def cardboard(rng: np.random.Generator, h: int, w: int,
              base_rgb: tuple[float, float, float] | None = None, corrugation_px: float = 0.0) -> np.ndarray:
    """Brown corrugated cardboard: blotches, horizontal fibres and faint flute stripes."""
    if base_rgb is None:
        tone = rng.uniform(0.85, 1.1)
        base_rgb = (178 * tone, 140 * tone, 98 * tone)
    base = np.asarray(base_rgb, np.float32)
    blotch = fractal_noise(rng, h, w, cells=3, octaves=4)
    fibre = fractal_noise(rng, h, w, cells=24, octaves=3, aspect=8.0)
    grain = rng.standard_normal((h, w)).astype(np.float32)
    shade = 1.0 + 0.06 * blotch + 0.035 * fibre + 0.02 * grain
    if corrugation_px > 0:
        y = np.arange(h, dtype=np.float32)[:, None]
        shade = shade + 0.015 * np.sin(2 * math.pi * y / corrugation_px + rng.uniform(0, 6.3))
    img = base[None, None, :] * shade[:, :, None]
    return _to_uint8(img)


def wood(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Plywood/wood grain: warped rings along x."""
    warp = fractal_noise(rng, h, w, cells=3, octaves=4, aspect=4.0)
    y = np.arange(h, dtype=np.float32)[:, None] / h
    period = rng.uniform(0.03, 0.06)
    rings = np.sin(2 * math.pi * (y + 0.04 * warp) / period)
    fine = fractal_noise(rng, h, w, cells=40, octaves=2, aspect=10.0)
    tone = rng.uniform(0.8, 1.1)
    base = np.array([150, 105, 65], np.float32) * tone
    shade = 1.0 + 0.12 * rings + 0.05 * fine
    return _to_uint8(base[None, None, :] * shade[:, :, None])


def concrete(rng: np.random.Generator, h: int, w: int, level: float = 120.0) -> np.ndarray:
    """Grey concrete/linoleum floor: speckle and low-frequency patches."""
    low = fractal_noise(rng, h, w, cells=4, octaves=5)
    speck = rng.standard_normal((h, w)).astype(np.float32)
    g = level * (1.0 + 0.08 * low + 0.05 * speck)
    tint = np.array([1.0, 0.98, 0.95], np.float32) * rng.uniform(0.9, 1.1, size=3).astype(np.float32)
    return _to_uint8(g[:, :, None] * tint[None, None, :])


def painted_wall(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Matt painted wall: a pale colour with faint roller marks."""
    colour = np.array(rng.choice([(205, 200, 190), (190, 200, 205), (210, 205, 180), (185, 190, 180),
                                  (200, 185, 175)]), np.float32)
    low = fractal_noise(rng, h, w, cells=3, octaves=4)
    roll = fractal_noise(rng, h, w, cells=20, octaves=2, aspect=0.2)
    shade = 1.0 + 0.04 * low + 0.015 * roll
    return _to_uint8(colour[None, None, :] * shade[:, :, None])


def _ink(rng: np.random.Generator) -> tuple[int, int, int]:
    choice = rng.random()
    if choice < 0.6:
        k = int(rng.integers(10, 50))
        return (k, k, k + int(rng.integers(0, 15)))
    if choice < 0.8:
        return (int(rng.integers(10, 40)), int(rng.integers(30, 70)), int(rng.integers(90, 160)))
    if choice < 0.92:
        return (int(rng.integers(140, 200)), int(rng.integers(20, 50)), int(rng.integers(20, 50)))
    return (int(rng.integers(20, 60)), int(rng.integers(90, 140)), int(rng.integers(30, 70)))


def _random_text(rng: np.random.Generator) -> str:
    r = rng.random()
    if r < 0.45:
        return str(rng.choice(_WORDS))
    if r < 0.8:
        letters = "ABCDEFGHJKLMNPRSTUVWXYZ"
        return "".join(rng.choice(list(letters), size=int(rng.integers(1, 4)))) + "-" + \
            str(int(rng.integers(10, 99999)))
    return f"{rng.choice(_WORDS)} {int(rng.integers(1, 999))}"


def _stamp(img: np.ndarray, patch: np.ndarray, mask: np.ndarray, x: int, y: int) -> None:
    """Composite ``patch`` (RGB) where ``mask`` > 0 into ``img`` at top-left (x, y), clipped to the image."""
    h, w = img.shape[:2]
    ph, pw = mask.shape
    x0, y0, x1, y1 = max(0, x), max(0, y), min(w, x + pw), min(h, y + ph)
    if x1 <= x0 or y1 <= y0:
        return
    m = mask[y0 - y:y1 - y, x0 - x:x1 - x, None].astype(np.float32) / 255.0
    region = img[y0:y1, x0:x1].astype(np.float32)
    img[y0:y1, x0:x1] = _to_uint8(region * (1 - m) + patch[y0 - y:y1 - y, x0 - x:x1 - x] * m)


def _mark(rng: np.random.Generator, size_px: int) -> tuple[np.ndarray, np.ndarray]:
    """One printed mark on a transparent patch: (rgb patch, alpha mask)."""
    s = max(12, int(size_px))
    kind = rng.random()
    ink = _ink(rng)
    if kind < 0.32:  # text
        text = _random_text(rng)
        font = int(rng.choice(_FONTS))
        thick = int(rng.integers(1, 4))
        scale = 1.0
        (tw, th), base = cv2.getTextSize(text, font, scale, thick)
        scale = s / max(tw, 1) * rng.uniform(0.7, 1.0)
        scale = max(scale, 0.3)
        (tw, th), base = cv2.getTextSize(text, font, scale, thick)
        mask = np.zeros((th + base + 6, tw + 6), np.uint8)
        cv2.putText(mask, text, (3, th + 3), font, scale, 255, thick, cv2.LINE_AA)
    elif kind < 0.45:  # barcode
        bw, bh = s, max(8, int(s * rng.uniform(0.3, 0.6)))
        mask = np.zeros((bh, bw), np.uint8)
        x = 2
        while x < bw - 2:
            wbar = int(rng.integers(1, 5))
            if rng.random() < 0.55:
                mask[:, x:x + wbar] = 255
            x += wbar + int(rng.integers(1, 4))
    elif kind < 0.58:  # arrows / "this side up"
        mask = np.zeros((s, s), np.uint8)
        n = int(rng.integers(1, 3))
        for k in range(n):
            cx = int(s * (k + 0.5) / n)
            pts = np.array([[cx, 2], [cx - s // (3 * n) - 2, s // 3], [cx - s // (8 * n) - 1, s // 3],
                            [cx - s // (8 * n) - 1, s - 3], [cx + s // (8 * n) + 1, s - 3],
                            [cx + s // (8 * n) + 1, s // 3], [cx + s // (3 * n) + 2, s // 3]], np.int32)
            cv2.fillPoly(mask, [pts], 255, cv2.LINE_AA)
    elif kind < 0.70:  # framed label with lines
        lw, lh = s, max(10, int(s * rng.uniform(0.4, 0.8)))
        mask = np.zeros((lh, lw), np.uint8)
        cv2.rectangle(mask, (1, 1), (lw - 2, lh - 2), 255, int(rng.integers(1, 3)))
        for k in range(int(rng.integers(1, 5))):
            yy = int(lh * (k + 1) / 6) + 2
            cv2.line(mask, (4, yy), (int(lw * rng.uniform(0.3, 0.95)), yy), 255, 1, cv2.LINE_AA)
        if rng.random() < 0.5:
            cv2.circle(mask, (int(lw * 0.8), int(lh * 0.6)), max(2, lh // 5), 255, -1, cv2.LINE_AA)
    elif kind < 0.80:  # symbols: circles, triangles, crosses
        mask = np.zeros((s, s), np.uint8)
        c = s // 2
        r = rng.random()
        if r < 0.33:
            cv2.circle(mask, (c, c), c - 2, 255, int(rng.integers(1, 4)), cv2.LINE_AA)
            cv2.circle(mask, (c, c), max(1, c // 3), 255, -1, cv2.LINE_AA)
        elif r < 0.66:
            pts = np.array([[c, 2], [s - 3, s - 3], [2, s - 3]], np.int32)
            cv2.polylines(mask, [pts], True, 255, int(rng.integers(1, 4)), cv2.LINE_AA)
            cv2.putText(mask, "!", (c - s // 10, s - s // 5), cv2.FONT_HERSHEY_SIMPLEX, s / 60, 255,
                        max(1, s // 20), cv2.LINE_AA)
        else:
            cv2.line(mask, (3, 3), (s - 3, s - 3), 255, max(1, s // 10), cv2.LINE_AA)
            cv2.line(mask, (s - 3, 3), (3, s - 3), 255, max(1, s // 10), cv2.LINE_AA)
    elif kind < 0.90:  # sticker: filled shape with knocked-out text
        sw, sh = s, max(10, int(s * rng.uniform(0.5, 1.0)))
        mask = np.zeros((sh, sw), np.uint8)
        if rng.random() < 0.5:
            cv2.rectangle(mask, (0, 0), (sw - 1, sh - 1), 255, -1)
        else:
            cv2.ellipse(mask, (sw // 2, sh // 2), (sw // 2 - 1, sh // 2 - 1), 0, 0, 360, 255, -1, cv2.LINE_AA)
        txt = str(int(rng.integers(0, 99)))
        cv2.putText(mask, txt, (sw // 5, int(sh * 0.7)), cv2.FONT_HERSHEY_SIMPLEX, sh / 45, 0,
                    max(1, sh // 15), cv2.LINE_AA)
        ink = tuple(int(v) for v in rng.integers(40, 230, size=3))  # type: ignore[assignment]
    else:  # marker scribble
        mask = np.zeros((s, s), np.uint8)
        pts = np.cumsum(rng.normal(0, s / 8, size=(int(rng.integers(4, 10)), 2)), axis=0) + s / 2
        pts = np.clip(pts, 2, s - 3).astype(np.int32)
        cv2.polylines(mask, [pts], False, 255, int(rng.integers(1, 4)), cv2.LINE_AA)
    angle = float(rng.choice([0.0, 90.0, 180.0, 270.0])) + float(rng.normal(0, 6))
    mh, mw = mask.shape
    diag = int(math.ceil(math.hypot(mh, mw))) + 2
    big = np.zeros((diag, diag), np.uint8)
    oy, ox = (diag - mh) // 2, (diag - mw) // 2
    big[oy:oy + mh, ox:ox + mw] = mask
    rot = cv2.getRotationMatrix2D((diag / 2, diag / 2), angle, 1.0)
    mask = cv2.warpAffine(big, rot, (diag, diag), flags=cv2.INTER_LINEAR)
    patch = np.empty((diag, diag, 3), np.float32)
    patch[:] = np.asarray(ink, np.float32)
    return patch, mask


def print_marks(rng: np.random.Generator, img: np.ndarray, count: int, size_range_px: tuple[int, int],
                keep_out: list[tuple[int, int, int, int]] | None = None, opacity: float = 0.9) -> np.ndarray:
    """Print ``count`` random marks (text, codes, arrows, labels, symbols, stickers, scribbles) on ``img``.

    ``keep_out`` rectangles (x0, y0, x1, y1) in pixels receive no ink (marks that would touch them are
    skipped and drawn elsewhere).  Returns ``img`` (modified in place).
    """
    h, w = img.shape[:2]
    placed, tries = 0, 0
    while placed < count and tries < count * 20:
        tries += 1
        size = int(rng.integers(size_range_px[0], size_range_px[1] + 1))
        patch, mask = _mark(rng, size)
        ph, pw = mask.shape
        x = int(rng.integers(-pw // 4, max(1, w - 3 * pw // 4)))
        y = int(rng.integers(-ph // 4, max(1, h - 3 * ph // 4)))
        if keep_out:
            ys, xs = np.nonzero(mask > 20)
            if len(xs) == 0:
                continue
            bx0, by0, bx1, by1 = x + xs.min(), y + ys.min(), x + xs.max(), y + ys.max()
            if any(bx0 < k[2] and bx1 > k[0] and by0 < k[3] and by1 > k[1] for k in keep_out):
                continue
        _stamp(img, patch, (mask.astype(np.float32) * opacity).astype(np.uint8), x, y)
        placed += 1
    return img


#: Aspect ratios (width / height) that dark, plain distractor rectangles avoid: a flat dark rectangle of the
#: entrance's aspect (0.48 / 0.28 = 1.71) cannot be told from the opening in one frame (the detector's
#: documented limit), so such perfect decoys are not generated.
DECOY_ASPECT_RANGE = (1.2, 2.5)


def poster_aspect(rng: np.random.Generator, kind: float) -> float:
    """Width / height for a poster of ``kind`` (see :func:`poster`)."""
    if 0.35 <= kind < 0.55:  # plain dark rectangle: keep clear of the entrance's aspect
        return float(rng.uniform(0.5, 1.0)) if rng.random() < 0.5 else float(rng.uniform(2.8, 3.6))
    return float(rng.uniform(0.6, 2.2))


def poster(rng: np.random.Generator, h: int, w: int, kind: float | None = None) -> np.ndarray:
    """A distractor: a framed poster, a dark rectangle or a window-like frame (all rectangles).

    ``kind`` in [0, 1) picks the type (drawn when None): < 0.35 a dark frame with a light middle (the opposite
    polarity of the entrance), < 0.55 a plain dark rectangle, else a colourful poster with marks.
    """
    kind = rng.random() if kind is None else kind
    if kind < 0.35:  # dark frame with a light middle: looks like an opening
        img = np.empty((h, w, 3), np.uint8)
        img[:] = rng.integers(20, 70)
        b = int(min(h, w) * rng.uniform(0.08, 0.2))
        img[b:h - b, b:w - b] = rng.integers(150, 230, size=3).astype(np.uint8)
        return img
    if kind < 0.55:  # plain dark rectangle (like a screen or a hole)
        img = np.empty((h, w, 3), np.uint8)
        img[:] = rng.integers(15, 60, size=3).astype(np.uint8)
        noise = (fractal_noise(rng, h, w, cells=3, octaves=3) * 6)[:, :, None]
        return _to_uint8(img.astype(np.float32) + noise)
    # colourful poster with blocks and text
    img = np.empty((h, w, 3), np.float32)
    img[:] = rng.integers(60, 240, size=3)
    for _ in range(int(rng.integers(3, 9))):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        x1, y1 = x0 + int(rng.integers(w // 8, w // 2)), y0 + int(rng.integers(h // 8, h // 2))
        colour = tuple(int(v) for v in rng.integers(0, 255, size=3))
        if rng.random() < 0.5:
            cv2.rectangle(img, (x0, y0), (x1, y1), colour, -1)
        else:
            cv2.circle(img, (x0, y0), int(rng.integers(h // 10, h // 3)), colour, -1, cv2.LINE_AA)
    out = _to_uint8(img)
    print_marks(rng, out, int(rng.integers(2, 6)), (w // 6, w // 2))
    cv2.rectangle(out, (0, 0), (w - 1, h - 1), (240, 240, 240), max(2, w // 40))
    return out


def plain_board(rng: np.random.Generator, h: int, w: int, level: float, px_per_m: float,
                tint: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> np.ndarray:
    """A plainly textured surface: soft blotches (5-30 cm) and a few flat-coloured shapes (3-15 cm, most
    within 0.6 m of the middle), instead of printed cardboard: what SIFT finds least to hold on to."""
    cell = max(4.0, 0.25 * px_per_m)
    g = np.zeros((h, w), np.float32)
    for c, a in ((cell, 0.6), (cell / 3.0, 0.3), (cell / 6.0, 0.1)):
        gy, gx = max(2, int(h / c) + 2), max(2, int(w / c) + 2)
        g += a * (cv2.resize(rng.random((gy, gx)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC) - 0.5)
    g = level * (1.0 + 0.3 * g)
    img = g[:, :, None] * (np.asarray(tint, np.float32) * rng.uniform(0.85, 1.15, 3).astype(np.float32))[None, None, :]
    for _ in range(int(rng.integers(3, 9))):
        col = tuple(float(v) for v in level * rng.uniform(0.55, 1.5, 3))
        c = (int(w / 2 + rng.uniform(-0.6, 0.6) * px_per_m), int(h / 2 + rng.uniform(-0.45, 0.45) * px_per_m))
        r = int(rng.uniform(0.015, 0.075) * px_per_m) + 1
        if rng.random() < 0.5:
            cv2.circle(img, c, r, col, -1, cv2.LINE_AA)
        else:
            cv2.rectangle(img, c, (c[0] + 2 * r, c[1] + int(2 * r * rng.uniform(0.4, 2.0))), col, -1)
    return _to_uint8(img)


def decoy(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """A dark look-alike of the entrance: a screen or dark print, a shelf, a dark photo or a picture frame."""
    kind = int(rng.integers(0, 4))
    img = np.full((h, w, 3), float(rng.uniform(12, 60)), np.float32) * rng.uniform(0.85, 1.15, 3).astype(np.float32)
    img += (fractal_noise(rng, h, w, cells=2, octaves=3) * float(rng.uniform(3, 12)))[:, :, None]
    if kind == 1:  # shelf: a few lighter boards
        for _ in range(int(rng.integers(1, 3))):
            y = int(rng.integers(h // 4, 3 * h // 4))
            cv2.line(img, (0, y), (w - 1, y), tuple(float(v) for v in rng.uniform(60, 140, 3)), max(1, h // 25))
    elif kind == 2:  # a dark photo: soft shapes
        for _ in range(int(rng.integers(1, 4))):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            cv2.circle(img, c, int(rng.integers(h // 8, h // 3)), tuple(float(v) for v in rng.uniform(20, 90, 3)),
                       -1, cv2.LINE_AA)
    elif kind == 3:  # picture frame: a thin light border
        cv2.rectangle(img, (0, 0), (w - 1, h - 1), tuple(float(v) for v in rng.uniform(150, 230, 3)),
                      max(1, w // 40))
    return _to_uint8(img)


# --------------------------------------------------------------------------------------------------
# The world's texture set

#: Texture sizes in pixels (width, height) by name; the world maps each over one surface (or repeats it).
SIZES: dict[str, tuple[int, int]] = {
    "box_outer_front": (768, 768),
    "box_outer_side": (512, 512),
    "box_outer_top": (512, 512),
    "box_inner_front": (1024, 1024),
    "box_inner_back": (768, 768),
    "box_inner_side": (768, 512),
    "box_inner_floor": (768, 512),
    "box_inner_lid": (768, 512),
    "box_rim": (64, 64),
    "stand": (512, 512),
    "floor": (1024, 1024),
    "ceiling": (512, 512),
    "wall_front": (1024, 384),
    "wall_back": (1024, 384),
    "wall_side": (1024, 384),
}


def entrance_keep_out_px(size_px: tuple[int, int], face_w_m: float, face_h_m: float, win_w_m: float,
                         win_h_m: float, band_m: float) -> tuple[int, int, int, int]:
    """Pixel rectangle covering the entrance plus a band around it on a face texture of ``size_px``."""
    w, h = size_px
    sx, sy = w / face_w_m, h / face_h_m
    x0 = (face_w_m / 2 - win_w_m / 2 - band_m) * sx
    x1 = (face_w_m / 2 + win_w_m / 2 + band_m) * sx
    y0 = (face_h_m / 2 - win_h_m / 2 - band_m) * sy
    y1 = (face_h_m / 2 + win_h_m / 2 + band_m) * sy
    return int(x0), int(y0), int(math.ceil(x1)), int(math.ceil(y1))


@functools.lru_cache(maxsize=4)
def world_textures(seed: int, print_density: float = 1.0, distractors: int = 4,
                   face_m: tuple[float, float] = (0.75, 0.75),
                   window_m: tuple[float, float] = (0.48, 0.28), interior: str = "printed",
                   decoys: int = 0) -> dict[str, np.ndarray]:
    """All the world's textures for a texture seed (cached; the arrays are read-only).

    ``face_m`` is the box's front face (width, height) and ``window_m`` the entrance, used to keep the printed
    marks on the outer front face at least 4 cm away from the entrance edges.  ``interior="plain"``: the
    inside of the box plainly textured (:func:`plain_board`) instead of printed cardboard.  ``decoys``: dark
    rectangles of the entrance's aspect (within +-6 %) on the room walls (:func:`decoy`, ``poster_d<k>``).
    """
    if interior not in ("printed", "plain"):
        raise InvalidArgument(f"interior must be 'printed' or 'plain', got {interior!r}")
    ss = np.random.SeedSequence([int(seed), 0x7E47])
    gens = {name: np.random.default_rng(child)
            for name, child in zip(list(SIZES) + [f"poster_{k}" for k in range(16)], ss.spawn(len(SIZES) + 16))}
    tex: dict[str, np.ndarray] = {}
    board_rng = np.random.default_rng(ss.spawn(1)[0])
    tone = board_rng.uniform(0.85, 1.1)
    board = (178 * tone, 140 * tone, 98 * tone)
    d = float(print_density)

    def sz(name: str) -> tuple[int, int]:
        return SIZES[name]

    w, h = sz("box_outer_front")
    img = cardboard(gens["box_outer_front"], h, w, board)
    keep = entrance_keep_out_px((w, h), face_m[0], face_m[1], window_m[0], window_m[1], 0.04)
    print_marks(gens["box_outer_front"], img, int(round(6 * d)), (60, 150), keep_out=[keep])
    tex["box_outer_front"] = img
    for name, n in (("box_outer_side", 5), ("box_outer_top", 3)):
        w, h = sz(name)
        img = cardboard(gens[name], h, w, board)
        tex[name] = print_marks(gens[name], img, int(round(n * d)), (50, 140))
    # inside: dense marks.  The inner front wall gets many marks of all sizes; the rest fewer.
    w, h = sz("box_inner_front")
    img = cardboard(gens["box_inner_front"], h, w, board, corrugation_px=11.0)
    print_marks(gens["box_inner_front"], img, int(round(70 * d)) + 10, (40, 170))
    print_marks(gens["box_inner_front"], img, int(round(90 * d)) + 10, (18, 50))
    tex["box_inner_front"] = img
    for name, big, small in (("box_inner_back", 25, 30), ("box_inner_side", 20, 25),
                             ("box_inner_floor", 14, 16), ("box_inner_lid", 12, 14)):
        w, h = sz(name)
        img = cardboard(gens[name], h, w, board, corrugation_px=11.0)
        print_marks(gens[name], img, int(round(big * d)), (40, 150))
        tex[name] = print_marks(gens[name], img, int(round(small * d)), (16, 40))
    if interior == "plain":
        prng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A1E]))
        level = float(np.mean(board)) * float(prng.uniform(0.8, 1.15))
        tint = tuple(float(b / np.mean(board)) for b in board)
        for name in ("box_inner_front", "box_inner_back", "box_inner_side", "box_inner_floor", "box_inner_lid"):
            w, h = sz(name)
            span = 0.75 if name in ("box_inner_front", "box_inner_back") else 1.2  # metres across the texture
            tex[name] = plain_board(prng, h, w, level, w / span, tint)
    w, h = sz("box_rim")
    rim = cardboard(gens["box_rim"], h, w, (board[0] * 0.8, board[1] * 0.8, board[2] * 0.8))
    tex["box_rim"] = rim
    w, h = sz("stand")
    tex["stand"] = wood(gens["stand"], h, w)
    w, h = sz("floor")
    tex["floor"] = concrete(gens["floor"], h, w, level=gens["floor"].uniform(95, 140))
    w, h = sz("ceiling")
    tex["ceiling"] = painted_wall(gens["ceiling"], h, w)
    for name in ("wall_front", "wall_back", "wall_side"):
        w, h = sz(name)
        tex[name] = painted_wall(gens[name], h, w)
    for k in range(int(distractors)):
        g = gens[f"poster_{k}"]
        kind = float(g.random())
        ph = int(g.integers(128, 256))
        pw = int(ph * poster_aspect(g, kind))
        tex[f"poster_{k}"] = poster(g, ph, min(pw, 768), kind)
    aspect = window_m[0] / window_m[1]
    for k in range(int(decoys)):
        g = np.random.default_rng(np.random.SeedSequence([int(seed), 0xDEC0, k]))
        ph = int(g.integers(96, 200))
        tex[f"poster_d{k}"] = decoy(g, ph, int(ph * aspect * math.exp(g.uniform(-0.06, 0.06))))
    for arr in tex.values():
        arr.setflags(write=False)
    return tex
