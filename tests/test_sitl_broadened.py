"""The SITL's randomisation no longer flatters the vision (issue 9): plain interiors, entrance-aspect
decoys, the video link's JPEG, defocus blur, and the wider lighting and noise ranges of ``random``."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from sitl import scenarios as S
from sitl.textures import world_textures


def _grad_energy(img: np.ndarray) -> float:
    g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32)
    return float(np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0)).mean() + np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1)).mean())


def test_plain_interior_is_plain_and_decoys_have_the_entrance_aspect():
    printed = world_textures(5)
    plain = world_textures(5, interior="plain", decoys=3)
    for name in ("box_inner_front", "box_inner_side"):
        assert _grad_energy(plain[name]) < 0.4 * _grad_energy(printed[name])
    assert printed["box_outer_front"] is not None and np.array_equal(printed["box_outer_front"], plain["box_outer_front"])
    decoys = [k for k in plain if k.startswith("poster_d")]
    assert len(decoys) == 3 and not any(k.startswith("poster_d") for k in printed)
    for k in decoys:
        h, w = plain[k].shape[:2]
        assert abs(math.log(w / h / (0.48 / 0.28))) < 0.07
        assert plain[k].mean() < 110  # dark
    with pytest.raises(ValueError):
        world_textures(5, interior="glossy")


def test_random_family_covers_the_vision_conditions():
    r = S.random_scenarios(60, seed=3)
    interior = [s.lighting.box_interior for s in r]
    assert min(interior) < 0.4 and max(interior) > 0.9
    assert 0.3 <= sum(s.textures.interior == "plain" for s in r) / len(r) <= 0.7
    assert sum(s.textures.decoys > 0 for s in r) > len(r) // 2
    q = [s.camera.jpeg_quality for s in r if s.camera.jpeg_quality]
    assert len(q) > len(r) // 2 and min(q) >= 50 and max(q) <= 70
    assert max(s.camera.noise_std_dn for s in r) > 6.5
    assert any(s.camera.blur_sigma_px > 0 for s in r)
    # a scenario reproduces from its TOML alone, new keys included
    for s in r[:5]:
        assert S.loads(S.dumps(s)) == s


def test_new_keys_are_validated():
    with pytest.raises(Exception, match="jpeg_quality"):
        S.CameraConfig(jpeg_quality=101)
    with pytest.raises(Exception, match="interior"):
        S.TextureConfig(interior="shiny")
    with pytest.raises(Exception, match="decoys"):
        S.TextureConfig(decoys=-1)


pytest.importorskip("mujoco")


def test_sensor_model_compresses_and_blurs():
    from sitl.world import World

    base = S.builtin("paper-1")[0]
    cams = {k: dataclasses.replace(base.camera, noise_std_dn=0.0, auto_exposure=False, **kw)
            for k, kw in (("raw", {}), ("jpeg", {"jpeg_quality": 55}), ("blur", {"blur_sigma_px": 1.2}))}
    imgs = {}
    for k, cam in cams.items():
        with World(dataclasses.replace(base, camera=cam)) as w:
            imgs[k] = w.render_frame().astype(np.float32)
    d_jpeg = np.abs(imgs["jpeg"] - imgs["raw"]).mean()
    assert 0.3 < d_jpeg < 8.0
    lap = {k: float(np.abs(cv2.Laplacian(v.mean(axis=2), cv2.CV_32F)).mean()) for k, v in imgs.items()}
    assert lap["blur"] < 0.7 * lap["raw"]


def test_inside_world_with_a_darker_room_beyond_and_its_lit_floor():
    from companion.config import PAPER_CAMERA
    from companion.errors import InvalidArgument
    from sitl import broad as B
    from sitl import synthetic as Syn

    lighter, darker = B.inside_world(5), B.inside_world(5, beyond="darker")
    assert np.array_equal(lighter.wall, darker.wall)  # the same box; only the room beyond differs
    assert np.array_equal(lighter.background, B.inside_world(5, beyond="lighter").background)
    sc = darker.render(Syn.ViewPose(distance_m=0.75), Syn.Degrade(), PAPER_CAMERA, seed=1)
    c = np.asarray(sc.corners_px)
    x0, x1, y0, y1 = int(c[:, 0].min()) + 8, int(c[:, 0].max()) - 8, int(c[:, 1].min()) + 8, int(c[:, 1].max()) - 8
    gray = cv2.cvtColor(sc.image, cv2.COLOR_BGR2GRAY).astype(float)
    wall = np.median(np.concatenate([gray[y0:y1, max(0, x0 - 40):x0 - 16].ravel(), gray[y0:y1, x1 + 16:x1 + 40].ravel()]))
    rows = np.median(gray[y0:y1, x0:x1], axis=1)
    assert rows[0] < 0.85 * wall                  # the room above the horizon darker than the box's inside
    assert rows[-1] > 1.4 * rows[0]               # its lit floor below it, across the opening's lower part
    assert (rows > 1.4 * rows[0]).mean() <= 0.55  # ... across no more than about half of it
    with pytest.raises(InvalidArgument):
        B.inside_world(5, beyond="dim")
