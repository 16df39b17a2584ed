"""Bad frames are refused with VisionInputError (a ValueError) that says what was expected, never cv2.error."""

from __future__ import annotations

import numpy as np
import pytest

from companion.config import PAPER_CAMERA, Window
from companion.errors import PassageError, VisionInputError
from sitl import synthetic as S
from companion.vision.checks import check_bgr, check_corners
from companion.vision.detector import WindowDetector
from companion.vision.homography import HomographyLocator

GOOD = np.zeros((360, 480, 3), np.uint8)

BAD = {
    "none": (None, "None"),
    "list": ([[1, 2, 3]], "list"),
    "empty": (np.zeros((0, 0, 3), np.uint8), "empty"),
    "float64": (np.zeros((360, 480, 3), np.float64), "float64"),
    "float32": (np.zeros((360, 480, 3), np.float32), "float32"),
    "uint16": (np.zeros((360, 480, 3), np.uint16), "uint16"),
    "bool": (np.zeros((360, 480, 3), bool), "bool"),
    "grey": (np.zeros((360, 480), np.uint8), "2-D"),
    "bgra": (np.zeros((360, 480, 4), np.uint8), "4 channels"),
    "two-channel": (np.zeros((360, 480, 2), np.uint8), "2 channels"),
    "4-d": (np.zeros((1, 360, 480, 3), np.uint8), "4 dimensions"),
    "wrong size": (np.zeros((480, 640, 3), np.uint8), "640 x 480"),
    "transposed": (np.zeros((480, 360, 3), np.uint8), "360 x 480"),
    "tiny": (np.zeros((4, 4, 3), np.uint8), "4 x 4"),
}


@pytest.fixture(scope="module")
def locator():
    w = S.inside_world(3)
    ref = w.render(S.REFERENCE_POSE)
    return HomographyLocator(ref.image, ref.corners_px)


@pytest.mark.parametrize("name", sorted(BAD))
def test_detector_refuses(name):
    img, words = BAD[name]
    with pytest.raises(VisionInputError, match=words) as exc:
        WindowDetector(PAPER_CAMERA, Window()).detect(img)
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, PassageError)
    assert "expected" in str(exc.value) and "uint8 BGR" in str(exc.value)


@pytest.mark.parametrize("name", sorted(BAD))
def test_locator_refuses(name, locator):
    img, words = BAD[name]
    with pytest.raises(VisionInputError, match=words):
        locator.locate(img)


@pytest.mark.parametrize("name", ["none", "float64", "grey", "bgra", "wrong size"])
def test_reference_refused(name):
    img, words = BAD[name]
    with pytest.raises(VisionInputError, match=words):
        HomographyLocator(img, np.array([[150, 120], [330, 120], [330, 225], [150, 225]], float))


def test_hints_in_messages():
    with pytest.raises(VisionInputError, match="COLOR_GRAY2BGR"):
        check_bgr(BAD["grey"][0])
    with pytest.raises(VisionInputError, match="COLOR_BGRA2BGR"):
        check_bgr(BAD["bgra"][0])
    with pytest.raises(VisionInputError, match="scaled"):
        check_bgr(BAD["wrong size"][0], PAPER_CAMERA)


def test_good_frames_pass_through_views():
    assert check_bgr(GOOD, PAPER_CAMERA) is GOOD
    flipped = np.zeros((360, 480, 3), np.uint8)[:, ::-1]  # a negative-stride view
    out = check_bgr(flipped, PAPER_CAMERA)
    assert out.flags.c_contiguous and out.shape == (360, 480, 3)
    assert WindowDetector().detect(flipped) is None
    big = np.zeros((720, 960, 3), np.uint8)[::2, ::2]  # strided view of the right size
    assert WindowDetector().detect(big) is None


def test_other_camera_size_is_accepted_when_the_camera_says_so():
    cam = PAPER_CAMERA.scaled(640, 480)
    assert WindowDetector(cam, Window()).detect(BAD["wrong size"][0]) is None


@pytest.mark.parametrize("corners", [None, [[1, 2], [3, 4]], [[0, 0], [1, 0], [1, np.nan], [0, 1]], "abcd"])
def test_bad_reference_corners(corners):
    with pytest.raises(VisionInputError):
        check_corners(corners)
    with pytest.raises(VisionInputError):
        HomographyLocator(GOOD, corners)
