"""Perception's in-flight Part 2 reference capture when the wall around the exit is too plain for it."""

from __future__ import annotations

import numpy as np

from companion.config import PAPER_CAMERA, Window
from companion.mission import Perception
from sitl import synthetic as S


def _plain_inside_frame() -> tuple[np.ndarray, np.ndarray]:
    """A featureless dim wall with the bright opening 0.85 m ahead, centred."""
    world = S.WallWorld(7, kind="inside")
    world.wall = np.full_like(world.wall, 50)
    world.background = np.full_like(world.background, 190)
    sc = world.render(S.REFERENCE_POSE)
    return sc.image, sc.corners_px


def test_a_plain_wall_is_no_reference_but_the_bright_opening_still_guides():
    img, corners = _plain_inside_frame()
    p = Perception(PAPER_CAMERA, Window())
    obs = p.observe("exit", img, 10.0)
    assert obs is not None and np.abs(obs.corners_px - corners).max() < 1.0
    assert p.locator is None and p.reference_captured_at is None and p.capture_failures == 1
    assert p.observe("exit", img, 10.2) is not None and p.capture_failures == 1   # not retried so soon
    assert p.observe("exit", img, 10.6) is not None and p.capture_failures == 2   # retried later
