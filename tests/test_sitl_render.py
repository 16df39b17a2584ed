"""The rendered camera against the pinhole model: entrance edges land where CameraModel.project puts them.

For each pose the entrance corners are projected with ``CameraModel.project`` from the true camera pose;
along each of the four projected sides, the rendered image's intensity edge is located to sub-pixel
precision on short perpendicular profiles, a line is fitted through those edge points, and the fitted
line must pass within 1 px of the projected corners at both ends.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.config import CameraModel
from sitl.render import mujoco_camera_attributes
from sitl.scenarios import CameraConfig, LightingConfig, TextureConfig, builtin
from sitl.world import World

# The test world: no prints near edges (print_density 0 still leaves a few marks inside), a dim interior
# for contrast, no sensor model involved (render_clean).
BASE = dataclasses.replace(builtin("paper-1")[0], textures=TextureConfig(seed=7, print_density=0.0, distractors=0),
                           lighting=LightingConfig(seed=3, box_interior=0.35))

MAX_ERR_PX = 1.0


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h, w = img.shape
    x = np.clip(x, 0, w - 1.001)
    y = np.clip(y, 0, h - 1.001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    a = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    b = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return a * (1 - fy) + b * fy


def edge_errors(gray: np.ndarray, corners: np.ndarray, half_window: float = 4.0) -> list[float]:
    """For each side of the quad ``corners`` (4 x 2), the distances (px) from its two projected corners to the
    line fitted through the rendered edge found near that side."""
    errs = []
    for k in range(4):
        p0, p1 = corners[k], corners[(k + 1) % 4]
        d = p1 - p0
        length = float(np.hypot(*d))
        t_hat = d / length
        n_hat = np.array([-t_hat[1], t_hat[0]])
        pts = []
        steps = np.linspace(-half_window, half_window, int(half_window * 8) + 1)
        for s in np.linspace(0.15, 0.85, 40):
            c = p0 + s * d
            xs, ys = c[0] + steps * n_hat[0], c[1] + steps * n_hat[1]
            prof = _bilinear(gray, xs, ys)
            g = np.abs(np.gradient(prof))
            i = int(np.argmax(g))
            if g[i] < 8.0 or i == 0 or i == len(g) - 1:
                continue
            # parabola through the peak for sub-sample precision
            den = g[i - 1] - 2 * g[i] + g[i + 1]
            off = 0.5 * (g[i - 1] - g[i + 1]) / den if den != 0 else 0.0
            pts.append(c + (steps[i] + off * (steps[1] - steps[0])) * n_hat)
        assert len(pts) >= 20, f"side {k}: the rendered edge was found at only {len(pts)} of 40 places"
        pts = np.array(pts)
        # robust line fit: total least squares, drop points > 1.5 px off, refit
        for _ in range(2):
            mean = pts.mean(axis=0)
            _, _, vt = np.linalg.svd(pts - mean)
            normal = vt[1]
            res = (pts - mean) @ normal
            keep = np.abs(res - np.median(res)) < 1.5
            if keep.sum() >= 15:
                pts = pts[keep]
        mean = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - mean)
        normal = vt[1]
        errs += [abs(float((p0 - mean) @ normal)), abs(float((p1 - mean) @ normal))]
    return errs


POSES = [
    # (position NED, yaw, roll, pitch, side)
    ((0.0, 0.0, -0.4), 0.0, 0.0, 0.0, "outside"),                      # paper-1 hover
    ((0.0, 1.5, -0.4), 0.0, 0.0, 0.0, "outside"),                      # paper-2
    ((0.0, 1.5, -2.0), 0.0, 0.0, 0.0, "outside"),                      # paper-4
    ((1.25, 0.0, -0.4), math.radians(-20), 0.0, 0.0, "outside"),       # paper-5
    ((1.9, 0.05, -0.98), 0.03, 0.0, 0.0, "outside"),                   # Part 1 alignment distance
    ((1.6, -0.3, -1.2), 0.15, math.radians(6), math.radians(-8), "outside"),  # tilted
    # Part 2, inside at 0.65 and 0.85 m: the room seen through the opening is bounded by the far (outer)
    # edge of the rim
    ((4.15, 0.02, -1.01), math.pi, 0.0, 0.0, "inside"),
    ((4.35, -0.05, -0.95), math.pi - 0.08, math.radians(-4), math.radians(3), "inside"),
]


@pytest.fixture(scope="module")
def world():
    w = World(BASE)
    yield w
    w.close()


def test_mujoco_camera_attributes_encode_the_intrinsics():
    cam = CameraModel()
    a = mujoco_camera_attributes(cam)
    assert a["focalpixel"] == "466.0 467.0"
    px, py = (float(v) for v in a["principalpixel"].split())
    assert px == pytest.approx(480 / 2 - 247.5) and py == pytest.approx(360 / 2 - 174.5)


def test_rendered_entrance_edges_match_camera_model(world):
    worst = 0.0
    for pos, yaw, roll, pitch, side in POSES:
        world.set_pose(pos, yaw, roll, pitch)
        view = world.project_entrance(side, plane="near" if side == "outside" else "far")
        assert view.in_image, (pos, view)
        gray = world.render_clean().astype(np.float64).mean(axis=2)
        errs = edge_errors(gray, view.corners_px)
        worst = max(worst, max(errs))
        assert max(errs) <= MAX_ERR_PX, f"pose {pos} yaw {yaw:.2f}: edge errors {np.round(errs, 2)} px"
    print(f"renderer vs CameraModel.project: max error {worst:.3f} px over {len(POSES)} poses")


def test_projection_check_detects_a_wrong_camera_model(world):
    """The check above is sharp: a model that differs by 3 px in cx/cy or 2 % in focal length fails it."""
    world.set_pose((1.9, 0.05, -0.98), 0.03)
    gray = world.render_clean().astype(np.float64).mean(axis=2)
    Rwc, c = world.camera_pose()
    pc = (world.layout.entrance_corners("outside") - c) @ Rwc
    good = CameraModel().project(pc)
    assert max(edge_errors(gray, good)) <= MAX_ERR_PX
    for wrong in (CameraModel(cx=250.0, cy=177.0), CameraModel(fx=466 * 1.02, fy=467 * 1.02)):
        assert max(edge_errors(gray, wrong.project(pc))) > 1.2


@pytest.mark.parametrize("cam,tilt", [
    (CameraModel(fx=520.0, fy=500.0, cx=300.0, cy=260.0, width=640, height=480), 0.0),
    (CameraModel(fx=300.0, fy=310.0, cx=170.0, cy=110.0, width=320, height=240), math.radians(12)),
])
def test_other_intrinsics_and_camera_tilt(cam, tilt):
    sc = dataclasses.replace(BASE, camera=CameraConfig(model=cam, tilt_rad=tilt, offset_m=(0.04, 0.0, 0.01)))
    with World(sc) as w:
        for pos, yaw in (((1.9, 0.05, -0.8), 0.03), ((1.2, -0.4, -1.15), 0.2)):
            w.set_pose(pos, yaw)
            view = w.project_entrance("outside")
            assert view.in_image
            img = w.render_clean()
            assert img.shape == (cam.height, cam.width, 3)
            errs = edge_errors(img.astype(np.float64).mean(axis=2), view.corners_px)
            assert max(errs) <= MAX_ERR_PX, (cam, tilt, pos, np.round(errs, 2))


def test_render_speed_and_close():
    with World(BASE) as w:
        w.set_pose((0.0, 0.0, -0.4), 0.0)
        w.render_clean()
        n = 20
        t0 = w.render_time_s
        for _ in range(n):
            w.render_clean()
        per = (w.render_time_s - t0) / n
        assert per < 0.02, f"render took {per * 1e3:.1f} ms per frame"
        assert w.camera.renderer is not None
    assert w.camera.renderer is None and w.closed


def test_sensor_model_noise():
    sc = dataclasses.replace(BASE, camera=CameraConfig(noise_std_dn=4.0))
    with World(sc) as w:
        w.set_pose((1.9, 0.0, -1.0), 0.0)
        clean = w.render_clean()[:, :, ::-1].astype(np.float64)
        a = w.render_frame().astype(np.float64)
        b = w.render_frame().astype(np.float64)
        inner = (slice(20, -20), slice(20, -20))
        assert 3.3 < (a - clean)[inner].std() < 4.7
        assert abs((a - clean)[inner].mean()) < 0.5
        assert not np.array_equal(a, b)  # fresh noise every frame


def test_sensor_model_motion_blur_follows_the_rotation():
    sc = dataclasses.replace(BASE, camera=CameraConfig(noise_std_dn=0.0, motion_blur=True, exposure_time_s=0.012))
    with World(sc) as w:
        w.set_pose((1.9, 0.0, -1.0), 0.0)
        sharp = w.render_frame().astype(np.float64).mean(axis=2)
        # yaw at 1 rad/s: the image moves horizontally by fx * 1 rad/s * 12 ms = 5.6 px during the exposure
        w.data.qvel[5] = 1.0
        blurred = w.render_frame().astype(np.float64).mean(axis=2)
        gx = lambda im: np.abs(np.diff(im, axis=1)).mean()  # noqa: E731
        gy = lambda im: np.abs(np.diff(im, axis=0)).mean()  # noqa: E731
        assert gx(blurred) < 0.75 * gx(sharp)
        assert gy(blurred) > 0.85 * gy(sharp)


def test_exposure_gain_jitter_and_auto_exposure():
    sc = dataclasses.replace(BASE, camera=CameraConfig(noise_std_dn=0.0, gain_jitter_std=0.05))
    with World(sc) as w:
        w.set_pose((1.9, 0.0, -1.0), 0.0)
        means = [w.render_frame(t=k / 30).mean() for k in range(10)]
        assert np.std(means) > 0.5
    sc = dataclasses.replace(BASE, camera=CameraConfig(noise_std_dn=0.0, auto_exposure=True,
                                                       auto_exposure_target_dn=150.0))
    with World(sc) as w:
        w.set_pose((1.9, 0.0, -1.0), 0.0)
        first = w.render_frame(t=0.0).mean()
        for k in range(1, 90):
            last = w.render_frame(t=k / 30).mean()
        assert first < 130 and last == pytest.approx(150, abs=12)


def _curve_errors(gray: np.ndarray, world_w: World, corners_world: np.ndarray, half_window: float = 4.0):
    """Distances (px) from projected points along each 3D entrance edge to the rendered edge."""
    errs = []
    for k in range(4):
        a, b = corners_world[k], corners_world[(k + 1) % 4]
        s = np.linspace(0.15, 0.85, 30)
        pts3 = a + s[:, None] * (b - a)
        uv, _ = world_w.project(pts3)
        uv2, _ = world_w.project(pts3 + 1e-3 * (b - a))
        for p, q in zip(uv, uv2):
            t_hat = (q - p) / np.linalg.norm(q - p)
            n_hat = np.array([-t_hat[1], t_hat[0]])
            steps = np.linspace(-half_window, half_window, int(half_window * 8) + 1)
            g = np.abs(np.gradient(_bilinear(gray, p[0] + steps * n_hat[0], p[1] + steps * n_hat[1])))
            i = int(np.argmax(g))
            if g[i] < 8.0 or i == 0 or i == len(g) - 1:
                continue
            den = g[i - 1] - 2 * g[i] + g[i + 1]
            off = 0.5 * (g[i - 1] - g[i + 1]) / den if den != 0 else 0.0
            errs.append(abs(steps[i] + off * (steps[1] - steps[0])))
    return np.array(errs)


def test_lens_distortion_is_rendered_and_projected_consistently():
    cam = CameraModel(dist=(-0.12, 0.03, 0.0, 0.0, 0.0))
    sc = dataclasses.replace(BASE, camera=CameraConfig(model=cam, noise_std_dn=0.0))
    with World(sc) as w:
        w.set_pose((1.5, 0.85, -0.75), 0.0)   # entrance near the image edge, where distortion is strong
        gray = w.render_frame().astype(np.float64).mean(axis=2)
        corners = w.layout.entrance_corners("outside")
        errs = _curve_errors(gray, w, corners)
        assert len(errs) >= 80
        assert np.median(errs) <= 0.6 and np.percentile(errs, 90) <= 1.0, np.percentile(errs, [50, 90, 100])
        # the pinhole projection of the same corners is clearly off in the distorted image
        Rwc, c = w.camera_pose()
        pin = CameraModel().project((corners - c) @ Rwc)
        dist = w.project_entrance("outside").corners_px
        assert np.abs(pin - dist).max() > 3.0


def test_a_distorting_lens_leaves_no_black_border():
    """With barrel distortion the delivered image's edges and corners come from the wider pinhole render
    (``sitl.render.pinhole_render_camera``), not from outside it: no black rim, as a real lens has none
    (before, pixels whose source fell outside the 480 x 360 render stayed black, a frame of strong
    edges around every image).  ``render_clean`` stays the camera's own pinhole image."""
    from sitl.render import pinhole_render_camera

    cam = CameraModel(fx=380.0, fy=380.0, dist=(-0.12, 0.05, 0.0, 0.0, 0.0))
    pin, pad = pinhole_render_camera(cam)
    assert pad >= 10 and (pin.width, pin.height) == (480 + 2 * pad, 360 + 2 * pad)
    assert (pin.cx, pin.cy, pin.fx) == (cam.cx + pad, cam.cy + pad, cam.fx) and not pin.dist
    assert pinhole_render_camera(CameraModel()) == (CameraModel(), 0)
    sc = dataclasses.replace(BASE, camera=CameraConfig(model=cam, noise_std_dn=0.0))
    with World(sc) as w:
        w.set_pose((1.5, 0.0, -0.75), 0.0)
        img = w.render_frame()
        assert img.shape == (360, 480, 3)
        rim = np.concatenate([img[:2].reshape(-1, 3), img[-2:].reshape(-1, 3), img[:, :2].reshape(-1, 3),
                              img[:, -2:].reshape(-1, 3)])
        assert rim.max(axis=1).min() > 20, "black pixels on the image's rim"
        assert w.render_clean().shape == (360, 480, 3)


def _inside_and_out(lighting: LightingConfig) -> dict[str, float]:
    """Mean grey levels: from inside, 0.8 m from the exit, through the opening and on the inner face around
    it; from outside, 1.8 m out, on the box face around the entrance and on the room wall beside it."""
    sc = dataclasses.replace(BASE, lighting=lighting)
    out = {}
    with World(sc) as w:
        lay = w.layout
        normal = np.asarray(lay.entrance_normal, float)
        yaw_in = math.atan2(-normal[1], -normal[0])
        inner = lay.to_world(np.array([lay.t, 0.0, 0.0]))
        for side, pos, yaw in (("in", inner - normal * 0.8, yaw_in + math.pi),
                               ("out", np.asarray(lay.entrance_center, float) + normal * 1.8, yaw_in)):
            w.set_pose(pos, yaw)
            gray = w.render_clean().astype(np.float64).mean(axis=2)
            q = w.project_entrance().corners_px
            x0, y0 = q.min(axis=0)
            x1, y1 = q.max(axis=0)
            wd, ht = x1 - x0, y1 - y0
            hole = gray[int(y0 + 0.2 * ht):int(y1 - 0.2 * ht), int(x0 + 0.2 * wd):int(x1 - 0.2 * wd)]
            # a band of the face just above the opening (the box face's margin is 23.5 cm tall there)
            face = gray[max(0, int(y0 - 0.35 * ht)):int(y0 - 0.1 * ht), int(x0):int(x1)]
            out[f"{side}_hole"], out[f"{side}_face"] = float(hole.mean()), float(face.mean())
            if side == "out":  # the room wall well beside the box face (the face is 1.56 x the opening wide)
                xr = int(x1 + 0.6 * wd)
                out["out_wall"] = float(gray[int(y0):int(y1), xr:xr + int(0.3 * wd)].mean())
    return out


def test_a_dark_room_is_seen_darker_than_the_box_inside_through_the_exit():
    lit = _inside_and_out(LightingConfig(seed=3, box_interior=0.35))
    dark = _inside_and_out(LightingConfig(seed=3, box_interior=0.35, room_albedo=0.1))
    # a lit room: the exit brighter than the box's inside around it; a dark room: darker
    assert lit["in_hole"] > 1.5 * lit["in_face"]
    assert dark["in_hole"] < 0.8 * dark["in_face"]
    # the box keeps its own light (its face and inside unchanged); only the room's surfaces darken
    assert abs(dark["in_face"] - lit["in_face"]) < 2.0 and abs(dark["out_face"] - lit["out_face"]) < 2.0
    assert dark["out_wall"] < 0.2 * lit["out_wall"] + 2.0
