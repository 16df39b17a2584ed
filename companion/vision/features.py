"""Part 2's features: upright SIFT descriptors on difference-of-Gaussian keypoints found *without* the
2x upsampling OpenCV's SIFT detector does first.

``cv2.SIFT.detectAndCompute`` doubles the image (``firstOctave = -1``) before it builds its scale
space: on a 240 x 180 frame it blurs, differences and scans a 480 x 360 octave, about 70 % of its time
(11 of 16 ms measured on the tuning frames, one thread; a blank frame costs as much as a textured one).
Here the scale space starts at the image's own resolution (octave 0: ``n_octave_layers + 3`` Gaussians
per octave, as Lowe's), the DoG extrema above the contrast threshold are kept when they pass the edge
test (principal-curvature ratio < ``edge_threshold``), refined to sub-pixel and sub-scale by one
quadratic step, spread over the image by a grid-bucketed budget and described by
``cv2.SIFT.compute`` with the keypoints provided, which then builds only the octaves the keypoints use,
from octave 0 (no upsampling, no DoG).

The descriptors are *upright* (angle 0): the camera of a multirotor hardly rolls relative to the wall it
faces, and the reference is taken by the same camera, so orientation assignment (and the duplicate
keypoints it makes) buys nothing but cost and ambiguity.

:func:`describe` is a pure function of the image, the mask and the settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.errors import InvalidArgument

_SIGMA0 = 1.6        # Lowe's base blur of octave 0
_INPUT_SIGMA = 0.5   # the blur a camera image is assumed to have already


@dataclass(frozen=True)
class FeatureSettings:
    """How :func:`describe` finds and describes keypoints.

    ``nfeatures``: the budget (strongest kept, at most ``2 * nfeatures / cells`` per cell of a ``grid``
    of cells, so one bright textured patch cannot take all of it; 0 = no budget);
    ``contrast_threshold``: as OpenCV's SIFT (divided by ``n_octave_layers``, on a 0..1 image);
    ``edge_threshold``: the largest principal-curvature ratio; ``octaves``: how many (from the image's own
    resolution down); ``grid``: cells across and down for the budget."""

    nfeatures: int = 400
    contrast_threshold: float = 0.03
    n_octave_layers: int = 3
    edge_threshold: float = 10.0
    octaves: int = 3
    grid: tuple[int, int] = (6, 4)

    def __post_init__(self) -> None:
        if self.nfeatures < 0 or self.n_octave_layers < 1 or self.octaves < 1 or self.contrast_threshold <= 0:
            raise InvalidArgument(f"bad feature settings {self}")


#: What Part 2 uses them with (tuned on the tuning sets): a budget of 250 and 4 layers per octave (finer
#: scale sampling makes up a little for the missing upsampled octave: 294 found of 600 frames with 4
#: layers, 278 with 3, the budget of 250 finding as many as 400 or 800).
DOG_SETTINGS = FeatureSettings(nfeatures=250, n_octave_layers=4)


def _octave_dogs(base: np.ndarray, layers: int) -> np.ndarray:
    """(layers + 2) x H x W DoG images of one octave from its base (already at sigma 1.6)."""
    k = 2.0 ** (1.0 / layers)
    gauss = [base]
    prev = _SIGMA0
    for i in range(1, layers + 3):
        total = _SIGMA0 * k ** i
        gauss.append(cv2.GaussianBlur(gauss[-1], (0, 0), math.sqrt(total * total - prev * prev)))
        prev = total
    return np.stack([gauss[i + 1] - gauss[i] for i in range(layers + 2)]), gauss[layers]


def _extrema(dog: np.ndarray, threshold: float, edge_threshold: float, border: int = 5):
    """(layer, y, x, value) of the refined DoG extrema of one octave passing contrast and edge tests."""
    n, h, w = dog.shape
    k3 = np.ones((3, 3), np.uint8)
    mx = [cv2.dilate(d, k3) for d in dog]
    mn = [cv2.erode(d, k3) for d in dog]
    cands = []
    for s in range(1, n - 1):
        d = dog[s]
        hi = np.maximum(np.maximum(mx[s - 1], mx[s + 1]), np.maximum(mx[s], threshold))
        lo = np.minimum(np.minimum(mn[s - 1], mn[s + 1]), np.minimum(mn[s], -threshold))
        m = ((d >= hi) | (d <= lo)).view(np.uint8)
        m[:border], m[-border:], m[:, :border], m[:, -border:] = 0, 0, 0, 0
        nz = cv2.findNonZero(m)
        if nz is not None:
            nz = nz.reshape(-1, 2)
            cands.append(np.column_stack([np.full(len(nz), s), nz[:, 1], nz[:, 0]]))
    if not cands:
        return np.zeros((0, 3)), np.zeros(0)
    c = np.concatenate(cands)
    s, y, x = c[:, 0], c[:, 1], c[:, 2]
    v = dog[s, y, x]
    dx = 0.5 * (dog[s, y, x + 1] - dog[s, y, x - 1])
    dy = 0.5 * (dog[s, y + 1, x] - dog[s, y - 1, x])
    ds = 0.5 * (dog[s + 1, y, x] - dog[s - 1, y, x])
    dxx = dog[s, y, x + 1] + dog[s, y, x - 1] - 2 * v
    dyy = dog[s, y + 1, x] + dog[s, y - 1, x] - 2 * v
    dss = dog[s + 1, y, x] + dog[s - 1, y, x] - 2 * v
    dxy = 0.25 * (dog[s, y + 1, x + 1] - dog[s, y + 1, x - 1] - dog[s, y - 1, x + 1] + dog[s, y - 1, x - 1])
    dxs = 0.25 * (dog[s + 1, y, x + 1] - dog[s + 1, y, x - 1] - dog[s - 1, y, x + 1] + dog[s - 1, y, x - 1])
    dys = 0.25 * (dog[s + 1, y + 1, x] - dog[s + 1, y - 1, x] - dog[s - 1, y + 1, x] + dog[s - 1, y - 1, x])
    # edge test on the 2 x 2 spatial Hessian
    tr, det = dxx + dyy, dxx * dyy - dxy * dxy
    r = edge_threshold
    ok = (det > 0) & (tr * tr * r < (r + 1) ** 2 * det)
    # one quadratic step in (x, y, s)
    hes = np.stack([np.stack([dxx, dxy, dxs], -1), np.stack([dxy, dyy, dys], -1), np.stack([dxs, dys, dss], -1)], -2)
    g = np.stack([dx, dy, ds], -1)
    detH = np.linalg.det(hes)
    ok &= np.abs(detH) > 1e-9
    off = np.zeros_like(g)
    if ok.any():
        off[ok] = -np.linalg.solve(hes[ok], g[ok][..., None])[..., 0]
    ok &= np.all(np.abs(off) < 1.0, axis=1)
    val = v + 0.5 * np.sum(g * off, axis=1)
    ok &= np.abs(val) > threshold * 2  # the final contrast test (OpenCV: |D| * layers >= threshold)
    pos = np.column_stack([s + off[:, 2], y + off[:, 1], x + off[:, 0]])
    return pos[ok], np.abs(val[ok])


def _bucket(xy: np.ndarray, strength: np.ndarray, size: tuple[int, int], nfeatures: int,
            grid: tuple[int, int]) -> np.ndarray:
    """Indices of the strongest ``nfeatures``, at most ``2 * nfeatures / cells`` in any cell."""
    order = np.argsort(-strength, kind="stable")
    if nfeatures <= 0 or len(order) <= nfeatures:
        return order
    gx, gy = grid
    w, h = size
    cell = (np.clip((xy[order, 0] * gx / w).astype(int), 0, gx - 1)
            + gx * np.clip((xy[order, 1] * gy / h).astype(int), 0, gy - 1))
    cap = max(1, int(math.ceil(2 * nfeatures / (gx * gy))))
    rank = np.zeros(len(order), int)
    counts = np.zeros(gx * gy, int)
    for i, c in enumerate(cell):  # rank within the cell, strongest first
        rank[i] = counts[c]
        counts[c] += 1
    keep = order[rank < cap]
    return keep[:nfeatures]


def describe(gray: np.ndarray, settings: FeatureSettings = FeatureSettings(), mask: np.ndarray | None = None,
             sift: cv2.SIFT | None = None) -> tuple[list[cv2.KeyPoint], np.ndarray | None]:
    """Keypoints (image pixels) and their upright SIFT descriptors (N x 128 float32, or None) of ``gray``
    (H x W uint8); ``mask`` (uint8, non-zero where keypoints may lie) as OpenCV's."""
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise InvalidArgument("describe needs a 2-D uint8 image")
    st = settings
    layers = st.n_octave_layers
    img = gray.astype(np.float32)
    base = cv2.GaussianBlur(img, (0, 0), math.sqrt(_SIGMA0 ** 2 - _INPUT_SIGMA ** 2))
    threshold = 0.5 * st.contrast_threshold / layers * 255.0
    pts, strength, octs = [], [], []
    for o in range(st.octaves):
        if min(base.shape) < 16:
            break
        dog, next_base = _octave_dogs(base, layers)
        pos, val = _extrema(dog, threshold, st.edge_threshold)
        if len(pos):
            pts.append(pos)
            strength.append(val)
            octs.append(np.full(len(pos), o))
        base = cv2.resize(next_base, (next_base.shape[1] // 2, next_base.shape[0] // 2),
                          interpolation=cv2.INTER_NEAREST)
    if not pts:
        return [], None
    pos, val, oct_ = np.concatenate(pts), np.concatenate(strength), np.concatenate(octs)
    scale = 2.0 ** oct_
    xy = np.column_stack([pos[:, 2] * scale, pos[:, 1] * scale])
    if mask is not None:
        xi = np.clip(np.round(xy[:, 0]).astype(int), 0, gray.shape[1] - 1)
        yi = np.clip(np.round(xy[:, 1]).astype(int), 0, gray.shape[0] - 1)
        inside = mask[yi, xi] > 0
        xy, pos, val, oct_, scale = xy[inside], pos[inside], val[inside], oct_[inside], scale[inside]
    keep = _bucket(xy, val, (gray.shape[1], gray.shape[0]), st.nfeatures, st.grid)
    s_layer, o_k = pos[keep, 0], oct_[keep]
    layer = np.clip(np.round(s_layer), 1, layers).astype(int)
    size = _SIGMA0 * 2.0 ** (s_layer / layers) * scale[keep] * 2.0
    sub = np.clip(np.round((s_layer - layer + 0.5) * 255), 0, 255).astype(int)
    octave = o_k.astype(int) | (layer << 8) | (sub << 16)
    kps = [cv2.KeyPoint(float(x), float(y), float(sz), 0.0, float(r), int(oc))
           for x, y, sz, r, oc in zip(xy[keep, 0], xy[keep, 1], size, val[keep], octave)]
    if not kps:
        return [], None
    sift = sift if sift is not None else cv2.SIFT_create(nOctaveLayers=layers)
    kps, desc = sift.compute(gray, kps)
    return list(kps), desc
