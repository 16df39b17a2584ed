"""EntranceConfirmer: the real entrance stays put in the odometry frame as the camera moves; a look-alike
at another range than its size suggests does not (pure geometry, exact numbers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.vision.confirm import EntranceConfirmer

ENTRANCE = np.array([3.5, 0.0, -1.0])  # world NED
DECOY = np.array([6.5, 0.0, -1.0])     # a print half the entrance's size, twice as far from the start


def _cam(point_ned, pos, yaw=0.0):
    """A world point in the camera frame (x right, y down, z forward) of a level vehicle at pos, yaw."""
    d = np.asarray(point_ned) - np.asarray(pos)
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, right = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    return np.array([right, d[2], fwd])


def _fly(conf, target_scale=1.0, steps=8, dx=0.05, dy=0.0, noise=0.0, seed=0):
    """Approach from (0.5, 0, -1): the detection's estimated centre is the true direction scaled by
    ``target_scale`` (1: the real entrance; 0.5: a look-alike twice as far as its size says)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(steps):
        pos = np.array([0.5 + k * dx, k * dy, -1.0])
        c = _cam(ENTRANCE if target_scale == 1.0 else DECOY, pos) * target_scale
        c = c + rng.normal(0, noise, 3)
        out.append(conf.update(c, 0.1 * k, pos, 0.0, 0.0, 0.0))
    return out


def test_real_entrance_is_confirmed_once_the_camera_has_moved():
    v = _fly(EntranceConfirmer(), noise=0.01)
    assert not v[0].confirmed and not v[2].confirmed          # too few frames / too little motion
    assert v[-1].confirmed and not v[-1].contradicted
    assert v[-1].spread_m < 0.06 and v[-1].baseline_m == pytest.approx(0.35)


def test_no_motion_no_proof():
    v = _fly(EntranceConfirmer(), dx=0.0)
    assert all(not x.confirmed and not x.contradicted for x in v)
    assert v[-1].spread_m < 1e-9


def test_look_alike_at_twice_the_range_is_contradicted_not_confirmed():
    # the print is twice as far as its size says: its world estimate walks with the camera
    v = _fly(EntranceConfirmer(), target_scale=0.5, dx=0.1)
    assert not any(x.confirmed for x in v)
    assert any(x.contradicted for x in v)


def test_sideways_motion_exposes_it_too():
    v = _fly(EntranceConfirmer(), target_scale=0.5, dx=0.0, dy=0.08)
    assert not any(x.confirmed for x in v) and any(x.contradicted for x in v)


def test_yaw_and_old_frames():
    conf = EntranceConfirmer(window_s=1.0)
    for k in range(6):  # turning on the spot while moving forward: the entrance stays put
        pos = np.array([0.5 + 0.06 * k, 0.0, -1.0])
        yaw = math.radians(4 * k)
        v = conf.update(_cam(ENTRANCE, pos, yaw), 0.1 * k, pos, 0.0, 0.0, yaw)
    assert v.confirmed
    v = conf.update(_cam(ENTRANCE, pos, yaw), 5.0, pos, 0.0, 0.0, yaw)  # a long gap: the track restarts
    assert v.frames == 1 and not v.confirmed
    assert not conf.update([0.0, 0.0, -1.0], 5.1, pos, 0, 0, 0).confirmed  # behind the camera: refused


def test_confirmation_holds_while_the_aligned_vehicle_hovers():
    conf = EntranceConfirmer()
    v = _fly(conf, noise=0.005)
    assert v[-1].confirmed
    pos = np.array([0.85, 0.0, -1.0])
    for k in range(30):  # 3 s of hovering in place: the window holds no motion any more
        v = conf.update(_cam(ENTRANCE, pos), 0.8 + 0.1 * k, pos, 0.0, 0.0, 0.0)
    assert v.baseline_m < 0.15 and v.confirmed
    far = conf.update(_cam(ENTRANCE + [0, 0.5, 0], pos), 3.9, pos, 0.0, 0.0, 0.0)
    assert not far.confirmed  # something else, away from the track
