"""Synthetic test scenes for the vision code: a textured wall with the entrance cut into it.

This is not a simulator (the SITL renders the paper's box with MuJoCo); it makes single frames with an
exactly known ground truth, fast, for the tests and for ``companion bench``:

* a planar wall (z = 0 in the wall frame: x right, y down, origin at the entrance centre, z into the box)
  with a procedural texture (multi-scale noise, cardboard/wood-like stripes and gradients, printed text
  and lines, random rectangles, including dark rectangles that are *not* the entrance),
* a rectangular opening of the entrance's size through which a second, differently textured plane is
  seen ``behind_m`` further away (the inside of the box from outside: darker; the room from inside the
  box: brighter),
* projected into a pinhole camera with ``cv2.warpPerspective`` of each texture by its plane homography
  ``K [r1 r2 t]`` and composited with the anti-aliased hole mask,
* degraded by lighting gain/offset and a shading ramp, blur, gaussian noise and JPEG compression.

Everything is deterministic from the seeds.  Poses (:class:`ViewPose`) are given relative to the
entrance: the camera's yaw/pitch/roll against the wall normal, the distance along the optical axis to the
entrance centre, and where that centre appears in the image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from companion.config import PAPER_CAMERA, CameraModel, Window
from companion.geometry import rot_x, rot_y, rot_z
from companion.errors import InvalidArgument

_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_PLAIN,
          cv2.FONT_HERSHEY_COMPLEX)


@dataclass(frozen=True)
class ViewPose:
    """Camera pose relative to the entrance.

    ``yaw_deg`` > 0: the camera is turned right (clockwise seen from above) of the wall normal, so the
    vehicle must yaw *left* to face the entrance (expect Eq. 8 < 0).  ``pitch_deg`` > 0: nose up.
    ``roll_deg``: rotation about the optical axis.  ``distance_m``: z of the entrance centre in the
    camera frame.  ``center_px``: where the entrance centre appears (default: the principal point).
    """

    distance_m: float = 1.5
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    center_px: tuple[float, float] | None = None

    def rotation(self) -> np.ndarray:
        """World (wall frame) <- camera rotation."""
        return (rot_y(math.radians(self.yaw_deg)) @ rot_x(math.radians(self.pitch_deg))
                @ rot_z(math.radians(self.roll_deg)))


@dataclass(frozen=True)
class Degrade:
    """Photometric degradations applied after rendering."""

    gain: float = 1.0
    offset: float = 0.0
    shading: float = 0.0       # amplitude of a linear illumination ramp across the image (0..1)
    blur_sigma: float = 0.0    # px
    noise_sigma: float = 0.0   # grey levels
    jpeg_quality: int | None = None

    @staticmethod
    def random(rng: np.random.Generator, strength: float = 1.0) -> "Degrade":
        s = strength
        if s <= 0:
            return Degrade()
        return Degrade(gain=float(rng.uniform(1 - 0.45 * s, 1 + 0.35 * s)),
                       offset=float(rng.uniform(-25 * s, 25 * s)),
                       shading=float(rng.uniform(0, 0.35 * s)),
                       blur_sigma=float(rng.choice([0.0, rng.uniform(0.3, 1.4 * s + 1e-6)])),
                       noise_sigma=float(rng.uniform(0, 7 * s)),
                       jpeg_quality=int(rng.integers(35, 95)) if rng.random() < 0.7 * s + 0.1 else None)


@dataclass
class Scene:
    """A rendered frame and its ground truth (corners TL, TR, BR, BL in pixels; None without entrance)."""

    image: np.ndarray
    camera: CameraModel
    pose: ViewPose
    degrade: Degrade
    has_entrance: bool
    corners_px: np.ndarray | None = None
    center_px: tuple[float, float] | None = None
    depth_m: float | None = None
    info: dict = field(default_factory=dict)

    @property
    def fully_visible(self) -> bool:
        if self.corners_px is None:
            return False
        c = self.corners_px
        return bool(np.all((c[:, 0] >= 0) & (c[:, 0] <= self.camera.width - 1)
                           & (c[:, 1] >= 0) & (c[:, 1] <= self.camera.height - 1)))


# ---------------------------------------------------------------------------------------------
# textures

def _smooth_noise(rng: np.random.Generator, h: int, w: int, cell: float) -> np.ndarray:
    gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
    return cv2.resize(rng.random((gh, gw)).astype(np.float32), (w, h), interpolation=cv2.INTER_CUBIC)


def _fbm(rng: np.random.Generator, h: int, w: int, cells=(200, 60, 16, 4), amps=(0.5, 0.3, 0.15, 0.1)):
    out = np.zeros((h, w), np.float32)
    for c, a in zip(cells, amps):
        out += a * (_smooth_noise(rng, h, w, c) - 0.5)
    return out


def _tint(grey: np.ndarray, bgr: tuple[float, float, float]) -> np.ndarray:
    return grey[..., None] * np.asarray(bgr, np.float32)[None, None, :]


def _surface(rng: np.random.Generator, h: int, w: int, base: float, kind: str) -> np.ndarray:
    """A float32 BGR surface of mean brightness ~``base`` (0..255): 'paint', 'cardboard' or 'wood'."""
    n = _fbm(rng, h, w)
    if kind == "paint":
        g = base * (1.0 + 0.25 * n)
        col = (1.0 + rng.uniform(-0.08, 0.08), 1.0 + rng.uniform(-0.08, 0.08), 1.0 + rng.uniform(-0.08, 0.08))
    else:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        period = rng.uniform(6, 18) if kind == "cardboard" else rng.uniform(15, 40)
        warp = _smooth_noise(rng, h, w, 150) * (1.0 if kind == "cardboard" else 2.5)
        along = xx if rng.random() < 0.5 else yy
        stripes = np.sin(2 * np.pi * (along / period + warp))
        amp = 0.05 if kind == "cardboard" else 0.14
        grad = (xx / w - 0.5) * rng.uniform(-0.2, 0.2) + (yy / h - 0.5) * rng.uniform(-0.2, 0.2)
        g = base * (1.0 + amp * stripes + 0.3 * n + grad)
        col = (0.62, 0.85, 1.05) if kind == "cardboard" else (0.55, 0.78, 1.0)
    return _tint(g, col)


def _marks(rng: np.random.Generator, img: np.ndarray, count: int, keepout: tuple[int, int, int, int] | None,
           dark_rects: int = 0, px_per_m: float = 140.0, size_scale: float = 1.0,
           window_aspect: float = 48 / 28) -> None:
    """Draw printed marks, text, lines and rectangles in place; nothing inside ``keepout`` (x0,y0,x1,y1).

    Sizes are in metres on the wall (scaled by ``px_per_m``); the dark rectangles are placed within
    1.3 m x 0.9 m of the centre, where the camera looks, with aspect ratios far from the entrance's.
    No printed rectangle has the entrance's aspect ratio (within 35 %): a flat rectangle of the
    entrance's shape and polarity cannot be told from the opening in a single frame.
    """
    h, w = img.shape[:2]
    k = px_per_m / 140.0 * size_scale

    def clear(x0, y0, x1, y1):
        if keepout is None:
            return True
        kx0, ky0, kx1, ky1 = keepout
        return x1 < kx0 or x0 > kx1 or y1 < ky0 or y0 > ky1

    for _ in range(count):
        kind = rng.integers(0, 5)
        col = tuple(float(v) for v in rng.uniform(10, 250, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        if kind == 0:  # text
            txt = "".join(rng.choice(list("ABCDEFGHKMNPRSTUVXYZ0123456789"), int(rng.integers(2, 8))))
            scale = float(rng.uniform(0.6, 2.5)) * k
            (tw, th), _ = cv2.getTextSize(txt, _FONTS[0], scale, 2)
            if clear(x, y - th, x + tw, y + 4):
                cv2.putText(img, txt, (x, y), _FONTS[int(rng.integers(0, 4))], scale, col,
                            max(1, int(rng.integers(1, 4) * k)), cv2.LINE_AA)
        elif kind == 1:  # line
            x2, y2 = x + int(rng.integers(-150, 150) * k), y + int(rng.integers(-150, 150) * k)
            if clear(min(x, x2), min(y, y2), max(x, x2), max(y, y2)):
                cv2.line(img, (x, y), (x2, y2), col, max(1, int(rng.integers(1, 5) * k)), cv2.LINE_AA)
        elif kind == 2:  # circle
            r = int(rng.integers(4, 40) * k)
            if clear(x - r, y - r, x + r, y + r):
                cv2.circle(img, (x, y), r, col, int(rng.choice([-1, 2, 3]) * k), cv2.LINE_AA)
        else:  # rectangle (filled or outline), any aspect but the entrance's (+-35 %)
            rw, rh = int(rng.integers(8, 120) * k), int(rng.integers(8, 120) * k)
            if abs(math.log(max(rw, 1) / max(rh, 1) / window_aspect)) < 0.3:
                continue
            if clear(x, y, x + rw, y + rh):
                cv2.rectangle(img, (x, y), (x + rw, y + rh), col, int(rng.choice([-1, -1, 2, 4]) * k))
    # dark rectangles that are not the entrance: aspect ratios far from the entrance's
    placed = 0
    for _ in range(dark_rects * 20):
        if placed >= dark_rects:
            break
        aspect = float(rng.choice([rng.uniform(0.25, 0.95), rng.uniform(2.7, 5.0)]))
        area_m2 = rng.uniform(0.02, 0.2)
        rw = int(math.sqrt(area_m2 * aspect) * px_per_m)
        rh = int(math.sqrt(area_m2 / aspect) * px_per_m)
        x = int(np.clip(w / 2 + rng.uniform(-1.3, 1.3) * px_per_m - rw / 2, 0, max(0, w - rw - 1)))
        y = int(np.clip(h / 2 + rng.uniform(-0.9, 0.9) * px_per_m - rh / 2, 0, max(0, h - rh - 1)))
        if not clear(x - 10, y - 10, x + rw + 10, y + rh + 10):
            continue
        shade = float(rng.uniform(10, 70))
        cv2.rectangle(img, (x, y), (x + rw, y + rh), (shade * 0.9, shade, shade * 1.1), -1)
        placed += 1


# ---------------------------------------------------------------------------------------------
# the world: wall with a hole and a plane behind it

class WallWorld:
    """A textured wall with (or without) the entrance, and a textured plane ``behind_m`` behind it.

    ``kind``: ``"outside"`` (the box face seen from the room: the inside of the box is darker, or brighter
    with ``polarity="bright"``), ``"inside"`` (the front wall seen from inside the box: the room beyond is
    brighter) or ``"none"`` (a wall with no entrance, only distractors).
    """

    def __init__(self, seed: int, window: Window = Window(), *, kind: str = "outside", polarity: str = "dark",
                 distractors: int = 3, marks: int = 60, extent_m: tuple[float, float] = (8.0, 5.0),
                 px_per_m: float = 140.0, behind_m: float | None = None) -> None:
        if kind not in ("outside", "inside", "none"):
            raise InvalidArgument(f"kind must be 'outside', 'inside' or 'none', got {kind!r}")
        if polarity not in ("dark", "bright"):
            raise InvalidArgument(f"polarity must be 'dark' or 'bright', got {polarity!r}")
        rng = np.random.default_rng(seed)
        self.window, self.kind, self.seed = window, kind, seed
        self.has_entrance = kind != "none"
        if kind == "inside":
            polarity = "bright"
            extent_m = (min(extent_m[0], 3.0), min(extent_m[1], 3.0))
            px_per_m = max(px_per_m, 500.0)
        self.polarity = polarity
        self.px_per_m = px_per_m
        self.behind_m = behind_m if behind_m is not None else (
            float(rng.uniform(2.0, 4.0)) if kind == "inside" else float(rng.uniform(0.8, 1.4)))
        tw, th = int(extent_m[0] * px_per_m), int(extent_m[1] * px_per_m)
        self.extent_m = (tw / px_per_m, th / px_per_m)
        # a bright opening needs a wall dark enough to stand out against it
        wall_base = float(rng.uniform(110, 200) if polarity == "dark" else rng.uniform(60, 140))
        wall = _surface(rng, th, tw, wall_base, str(rng.choice(["paint", "cardboard", "wood"])))
        cx, cy = tw // 2, th // 2
        ww, wh = window.width_m * px_per_m, window.height_m * px_per_m
        # the box face (a panel around the opening) on the room wall, seen from outside
        if kind != "inside" and (rng.random() < 0.8 or kind == "outside"):
            # the paper's 75 x 75 cm box face (what the detector's face check looks for), a little lighter
            # or darker than the wall
            rng.uniform(1.4, 1.8)  # (the draw of the former random panel size: keeps the seeds' scenes)
            side = 0.375 * px_per_m
            f = float(rng.uniform(0.8, 1.2))
            f = f + 0.15 if f >= 1.0 else f - 0.15
            panel = _surface(rng, int(2 * side), int(2 * side), f * wall_base, "cardboard")
            y0, x0 = int(cy - side), int(cx - side)
            wall[y0:y0 + panel.shape[0], x0:x0 + panel.shape[1]] = panel[: th - y0, : tw - x0]
        keep = (int(cx - ww / 2 - 6), int(cy - wh / 2 - 6), int(cx + ww / 2 + 6), int(cy + wh / 2 + 6))
        wall = np.clip(wall, 0, 255).astype(np.uint8)
        _marks(rng, wall, marks if kind != "inside" else marks * 8,
               keep if self.has_entrance else None, dark_rects=distractors, px_per_m=px_per_m,
               size_scale=1.0 if kind != "inside" else 0.3, window_aspect=window.aspect)
        if kind == "inside":  # printed cardboard: fine grain and speckle that SIFT can hold on to
            grain = (_smooth_noise(rng, th, tw, 4.0) - 0.5) * 30.0
            grainy = wall.astype(np.float32) + grain[..., None]
            wall = np.clip(grainy, 0, 255).astype(np.uint8)
        self.wall = wall
        # what is seen through the opening
        bw, bh = int(3.0 * px_per_m / (2 if kind == "inside" else 1)), int(2.0 * px_per_m / (2 if kind == "inside" else 1))
        self.bg_px_per_m = bw / 3.0
        if polarity == "dark":
            bg = np.clip(_surface(rng, bh, bw, float(rng.uniform(0.5, 1.0)) * wall_base, "cardboard"), 0, 255)
            bg = bg.astype(np.uint8)
            _marks(rng, bg, 8, None, px_per_m=self.bg_px_per_m)
            bg = bg.astype(np.float32) * float(rng.uniform(0.2, 0.5))  # the marks too are in the shadow
        else:
            bg = np.clip(_surface(rng, bh, bw, float(rng.uniform(1.25, 1.6)) * wall_base, "paint"), 0, 255)
            bg = bg.astype(np.uint8)
            _marks(rng, bg, 15, None, px_per_m=self.bg_px_per_m, size_scale=0.5)
            bg = np.maximum(bg, 0.8 * float(np.median(bg)))  # brighter room, few dark marks
        self.background = np.clip(bg, 0, 255).astype(np.uint8)

    # -- geometry
    @staticmethod
    def camera_position(pose: ViewPose, camera: CameraModel) -> np.ndarray:
        u, v = pose.center_px if pose.center_px is not None else (camera.cx, camera.cy)
        ray = np.array([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, 1.0])
        return -pose.distance_m * (pose.rotation() @ ray)

    @staticmethod
    def plane_homography(pose: ViewPose, camera: CameraModel, z_m: float = 0.0) -> np.ndarray:
        """Pixels <- metric (x, y, 1) on the plane z = z_m of the wall frame: K [r1 r2 t]."""
        rt = pose.rotation().T
        c = WallWorld.camera_position(pose, camera)
        t = rt @ (np.array([0.0, 0.0, z_m]) - c)
        return camera.K @ np.column_stack([rt[:, 0], rt[:, 1], t])

    def corners_px(self, pose: ViewPose, camera: CameraModel) -> np.ndarray:
        h = self.plane_homography(pose, camera)
        p = np.column_stack([self.window.corners_m(), np.ones(4)]) @ h.T
        return p[:, :2] / p[:, 2:3]

    # -- rendering
    def _warp(self, tex: np.ndarray, ppm: float, h_m: np.ndarray, camera: CameraModel) -> np.ndarray:
        th, tw = tex.shape[:2]
        a = np.array([[1 / ppm, 0, -tw / (2 * ppm)], [0, 1 / ppm, -th / (2 * ppm)], [0, 0, 1]])
        return cv2.warpPerspective(tex, h_m @ a, camera.size, flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REFLECT)

    def render(self, pose: ViewPose, degrade: Degrade = Degrade(), camera: CameraModel = PAPER_CAMERA,
               seed: int = 0) -> Scene:
        h_wall = self.plane_homography(pose, camera)
        img = self._warp(self.wall, self.px_per_m, h_wall, camera).astype(np.float32)
        corners = center = depth = None
        if self.has_entrance:
            corners = self.corners_px(pose, camera)
            h_bg = self.plane_homography(pose, camera, self.behind_m)
            bg = self._warp(self.background, self.bg_px_per_m, h_bg, camera).astype(np.float32)
            a = _coverage(corners, camera.width, camera.height)[..., None]
            img = img * (1 - a) + bg * a
            p = np.array([0.0, 0.0, 1.0]) @ h_wall.T
            center = (float(p[0] / p[2]), float(p[1] / p[2]))
            depth = float(pose.distance_m)
        img = _degrade(img, degrade, np.random.default_rng(seed))
        return Scene(image=img, camera=camera, pose=pose, degrade=degrade, has_entrance=self.has_entrance,
                     corners_px=corners, center_px=center, depth_m=depth,
                     info={"world_seed": self.seed, "kind": self.kind, "polarity": self.polarity})


def _coverage(corners: np.ndarray, width: int, height: int) -> np.ndarray:
    """Anti-aliased area coverage (0..1) of a convex quad (clockwise on screen), pixel centres at integers.

    ``clip(0.5 + signed distance to the nearest side)``: unbiased along the sides, unlike
    ``cv2.fillPoly(..., LINE_AA)`` whose filled region is about half a pixel too large.
    """
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    dist = np.full((height, width), np.inf, np.float32)
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        n = (d[1], -d[0])  # outward
        dist = np.minimum(dist, -((xx - a[0]) * n[0] + (yy - a[1]) * n[1]))
    return np.clip(0.5 + dist, 0.0, 1.0)


def _degrade(img: np.ndarray, d: Degrade, rng: np.random.Generator) -> np.ndarray:
    if d.blur_sigma > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), d.blur_sigma)
    h, w = img.shape[:2]
    if d.shading > 0:
        ang = rng.uniform(0, 2 * np.pi)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        ramp = ((xx / w - 0.5) * math.cos(ang) + (yy / h - 0.5) * math.sin(ang)) * 2 * d.shading
        img = img * (1.0 + ramp)[..., None]
    img = img * d.gain + d.offset
    if d.noise_sigma > 0:
        img = img + rng.normal(0, d.noise_sigma, img.shape).astype(np.float32)
    out = np.clip(img, 0, 255).astype(np.uint8)
    if d.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(d.jpeg_quality)])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out


# ---------------------------------------------------------------------------------------------
# random scenes

def _fit_in_view(world: WallWorld, pose: ViewPose, camera: CameraModel, rng: np.random.Generator,
                 margin: float) -> ViewPose:
    """Move where the centre appears until the whole entrance is inside the image with a margin."""
    for _ in range(30):
        c = world.corners_px(pose, camera)
        if (c[:, 0].min() >= margin and c[:, 0].max() <= camera.width - 1 - margin
                and c[:, 1].min() >= margin and c[:, 1].max() <= camera.height - 1 - margin):
            return pose
        u, v = pose.center_px if pose.center_px is not None else (camera.cx, camera.cy)
        pose = replace(pose, center_px=(0.7 * u + 0.3 * camera.width / 2, 0.7 * v + 0.3 * camera.height / 2))
    return replace(pose, center_px=None)


def random_pose(rng: np.random.Generator, camera: CameraModel = PAPER_CAMERA, *,
                distance_m: tuple[float, float] = (0.8, 3.0), yaw_deg: float = 20.0,
                tilt_deg: float = 5.0) -> ViewPose:
    return ViewPose(distance_m=float(rng.uniform(*distance_m)), yaw_deg=float(rng.uniform(-yaw_deg, yaw_deg)),
                    pitch_deg=float(rng.uniform(-tilt_deg, tilt_deg)),
                    roll_deg=float(rng.uniform(-tilt_deg, tilt_deg)),
                    center_px=(float(rng.uniform(0.2, 0.8) * camera.width),
                               float(rng.uniform(0.2, 0.8) * camera.height)))


def random_outside_scene(seed: int, camera: CameraModel = PAPER_CAMERA, window: Window = Window(), *,
                         polarity: str = "dark", distractors: int | None = None, degrade_strength: float = 1.0,
                         pose: ViewPose | None = None, **pose_ranges) -> Scene:
    """Part 1 test frame: the entrance fully in view from a random pose, with distractors and degradations."""
    rng = np.random.default_rng(seed)
    nd = int(rng.integers(1, 5)) if distractors is None else distractors
    world = WallWorld(int(rng.integers(0, 2**31)), window, kind="outside", polarity=polarity, distractors=nd)
    if pose is None:
        pose = _fit_in_view(world, random_pose(rng, camera, **pose_ranges), camera, rng, margin=6.0)
    return world.render(pose, Degrade.random(rng, degrade_strength), camera, seed=int(rng.integers(0, 2**31)))


def random_empty_scene(seed: int, camera: CameraModel = PAPER_CAMERA, window: Window = Window(), *,
                       distractors: int | None = None, degrade_strength: float = 1.0) -> Scene:
    """A wall with no entrance, but with dark rectangles of other aspect ratios and printed marks."""
    rng = np.random.default_rng(seed)
    nd = int(rng.integers(3, 8)) if distractors is None else distractors
    world = WallWorld(int(rng.integers(0, 2**31)), window, kind="none", distractors=nd, marks=80)
    pose = random_pose(rng, camera)
    return world.render(pose, Degrade.random(rng, degrade_strength), camera, seed=int(rng.integers(0, 2**31)))


def inside_world(seed: int, window: Window = Window()) -> WallWorld:
    """The front wall of the box seen from inside: textured, the room beyond the opening brighter."""
    return WallWorld(seed, window, kind="inside")


#: Where Part 2 takes its reference from: centred, 0.85 m from the opening, facing it.
REFERENCE_POSE = ViewPose(distance_m=0.85)


def random_inside_pose(rng: np.random.Generator, camera: CameraModel = PAPER_CAMERA, *, partial: bool = False,
                       distance_m: tuple[float, float] = (0.55, 1.1), yaw_deg: float = 12.0,
                       tilt_deg: float = 5.0) -> ViewPose:
    """A Part 2 view; with ``partial`` the entrance centre is pushed near an image border."""
    if partial:
        side = rng.integers(0, 4)
        u = float(rng.uniform(0.2, 0.8) * camera.width)
        v = float(rng.uniform(0.2, 0.8) * camera.height)
        if side == 0:
            u = float(rng.uniform(0.0, 0.12) * camera.width)
        elif side == 1:
            u = float(rng.uniform(0.88, 1.0) * camera.width)
        elif side == 2:
            v = float(rng.uniform(0.0, 0.12) * camera.height)
        else:
            v = float(rng.uniform(0.88, 1.0) * camera.height)
        center = (u, v)
    else:
        center = (float(rng.uniform(0.35, 0.65) * camera.width), float(rng.uniform(0.35, 0.65) * camera.height))
    return ViewPose(distance_m=float(rng.uniform(*distance_m)), yaw_deg=float(rng.uniform(-yaw_deg, yaw_deg)),
                    pitch_deg=float(rng.uniform(-tilt_deg, tilt_deg)),
                    roll_deg=float(rng.uniform(-tilt_deg, tilt_deg)), center_px=center)


def inside_sequence(world: WallWorld, n: int, seed: int = 0, camera: CameraModel = PAPER_CAMERA,
                    degrade_strength: float = 0.5) -> list[Scene]:
    """``n`` frames of a smooth flight inside the box toward the exit (30 fps-like motion), some partial."""
    rng = np.random.default_rng(seed)
    ph = rng.uniform(0, 2 * np.pi, 4)
    d0 = Degrade.random(rng, degrade_strength)
    out = []
    for i in range(n):
        s = i / max(1, n - 1)
        pose = ViewPose(distance_m=1.05 - 0.4 * s + 0.03 * math.sin(6 * s + ph[0]),
                        yaw_deg=8.0 * math.sin(3 * s + ph[1]), pitch_deg=3.0 * math.sin(5 * s + ph[2]),
                        roll_deg=3.0 * math.sin(4 * s + ph[3]),
                        center_px=(camera.cx + 0.35 * camera.width * math.sin(2.5 * s + ph[1]),
                                   camera.cy + 0.3 * camera.height * math.cos(2.0 * s + ph[2])))
        out.append(world.render(pose, d0, camera, seed=seed * 100003 + i))
    return out
