"""`companion reference`: Part 2 references from photos, with corners found or given, and the check."""

from __future__ import annotations

import argparse
import json

import cv2
import numpy as np
import pytest

from companion.commands import reference as cmd
from companion.config import PAPER_CAMERA, Window
from companion.reference import ReferenceError, load_reference, make_reference
from companion.vision.homography import HomographyLocator
from sitl import synthetic as S


def _run(argv, capsys):
    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    code = cmd.run(p.parse_args(argv))
    return code, capsys.readouterr().out


@pytest.fixture(scope="module")
def inside():
    world = S.inside_world(7)
    return world, world.render(S.REFERENCE_POSE, S.Degrade(), PAPER_CAMERA, seed=1)


def test_reference_from_a_photo_with_corners_found_automatically(inside, tmp_path, capsys):
    world, scene = inside
    photo = tmp_path / "exit.jpg"
    big = cv2.resize(scene.image, (960, 720), interpolation=cv2.INTER_CUBIC)  # the camera's full resolution
    cv2.imwrite(str(photo), big, [cv2.IMWRITE_JPEG_QUALITY, 95])
    code, out = _run([str(photo), "--out", str(tmp_path / "ref"), "--json"], capsys)
    r = json.loads(out)
    assert code == 0 and r["usable"] and r["problems"] == []
    assert np.abs(np.array(r["corners_px"]) - scene.corners_px).max() < 1.5  # scaled to 480 x 360
    assert r["features"] >= 40 and r["sides_with_features"] == 4 and r["moved_error_px"] < 2.0
    ref = load_reference(tmp_path / "ref")
    assert ref.image.shape == (360, 480, 3)
    # the reference works on other views of the exit
    loc = HomographyLocator(ref.image, ref.corners_px, PAPER_CAMERA, Window())
    found = 0
    for i, view in enumerate(S.inside_sequence(world, 6, seed=3)):
        obs = loc.locate(view.image)
        if obs is not None and view.center_px is not None:
            found += 1
            assert np.hypot(*np.subtract(obs.center_px, view.center_px)) < 2.0
    assert found >= 4


def test_given_corners_and_a_reference_without_texture(tmp_path, capsys):
    img = np.full((360, 480, 3), 90, np.uint8)
    cv2.rectangle(img, (150, 110), (330, 215), (240, 240, 240), -1)  # a bright opening on a bare wall
    path = tmp_path / "bare.png"
    cv2.imwrite(str(path), img)
    code, out = _run([str(path), "--corners", "150,110,330,110,330,215,150,215", "--out", str(tmp_path / "r"),
                      "--json"], capsys)
    r = json.loads(out)
    assert code == 1 and not r["usable"] and r["out"] is None
    assert any("features" in p for p in r["problems"])
    assert r["corners_px"] == [[150.0, 110.0], [330.0, 110.0], [330.0, 215.0], [150.0, 215.0]]
    assert not (tmp_path / "r").exists()
    with pytest.raises(ReferenceError, match="8 numbers"):
        _run([str(path), "--corners", "1,2,3", "--out", str(tmp_path / "r")], capsys)


def test_refusals_say_what_to_do(inside, tmp_path):
    _, scene = inside
    with pytest.raises(ReferenceError, match="not found"):
        make_reference(np.full((360, 480, 3), 128, np.uint8), PAPER_CAMERA, Window())
    with pytest.raises(ReferenceError, match="aspect"):
        make_reference(cv2.resize(scene.image, (640, 360)), PAPER_CAMERA, Window())
    with pytest.raises(ReferenceError, match="whole opening"):
        make_reference(scene.image, PAPER_CAMERA, Window(), corners=[[-20, 10], [100, 10], [100, 80], [-20, 80]])
    with pytest.raises(ReferenceError, match="not a reference folder"):
        load_reference(tmp_path)
