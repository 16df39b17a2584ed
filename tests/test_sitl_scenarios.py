"""Scenarios: the paper's starts, TOML round trip and validation, random scenarios, resolve()."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from companion.config import Box, Thresholds
from companion.errors import ConfigError
from sitl import scenarios as S


def test_paper_scenarios():
    six = S.builtin("paper")
    assert [s.name for s in six] == [f"paper-{k}" for k in range(1, 7)]
    starts = [(s.start.position_ned_m, round(math.degrees(s.start.yaw_rad), 6)) for s in six]
    assert starts == [((0.0, 0.0, -0.4), 0.0), ((0.0, 1.5, -0.4), 0.0), ((0.0, -1.5, -0.4), 0.0),
                      ((0.0, 1.5, -2.0), 0.0), ((1.25, 0.0, -0.4), -20.0), ((1.25, 0.0, -0.4), 20.0)]
    for s in six:
        assert s.start.height_m == -s.start.position_ned_m[2]
        assert (s.box.front_x_m, s.box.center_y_m, s.box.entrance_height_m, s.box.yaw_rad) == (3.5, 0.0, 1.0, 0.0)
        assert s.box.width_m == 0.75 and s.window.width_m == 0.48 and s.window.height_m == 0.28
        # the entrance is in view from the hover pose and the Part 1 band is ahead of the start
        assert S.entrance_in_view(s)
        assert s.box.front_x_m - s.start.position_ned_m[0] > Thresholds().d_t2_m
    assert S.builtin("paper-3") == [six[2]]
    assert S.builtin("default")[0].start == six[0].start
    assert len({s.seed for s in six}) == 6
    with pytest.raises(ConfigError, match="unknown scenario"):
        S.builtin("paper-7")


def test_toml_round_trip(tmp_path: Path):
    for sc in S.builtin("paper") + S.random_scenarios(3, seed=9):
        text = S.dumps(sc)
        assert S.loads(text) == sc
        p = S.save(sc, tmp_path / f"{sc.name}.toml")
        assert S.load(p) == sc
    # keys left out keep defaults
    sc = S.loads('name = "x"\n[start]\nposition_ned_m = [0.5, 0.2, -0.8]\n')
    assert sc.start.position_ned_m == (0.5, 0.2, -0.8) and sc.camera == S.CameraConfig()


@pytest.mark.parametrize("text,match", [
    ('nmae = "typo"\n', "unknown key"),
    ('[camera]\nfsp = 30\n', r"unknown key\(s\) fsp in \[camera\]"),
    ('[camera.model]\nfx = "big"\n', "camera.model.fx"),
    ('[camera]\nfps = -1.0\n', "camera.fps"),
    ('[start]\nposition_ned_m = [0.0, 0.0, 0.4]\n', "above the floor"),
    ('[start]\nposition_ned_m = [4.0, 0.0, -1.0]\n', "box"),
    ('[physics]\ntimestep_s = 0.01\n', "200 Hz"),
    ('[aero]\nground_effect = "yes"\n', "aero.ground_effect"),
    ('[box]\nentrance_height_m = 0.2\n', "entrance_height_m"),
    ('[box]\nwidth_m = -0.75\n', r"in \[box\]: box.width_m must be > 0"),
    ('[window]\nwidth_m = 0.9\n', "window .* must be smaller than the box"),
    ('[box]\nwidth_m = 0.7\n[box.box]\nwidth_m = 0.75\n', r"width_m given in both \[box\] and \[box.box\]"),
    ('this is not toml', "not valid TOML"),
])
def test_bad_scenarios_are_config_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        S.loads(text)


def test_random_scenarios_are_reproducible_varied_and_in_view():
    a, b = S.random_scenarios(12, seed=3), S.random_scenarios(12, seed=3)
    assert a == b
    assert a != S.random_scenarios(12, seed=4)
    reg = S.RANDOM_START_REGION
    for sc in a:
        x, y, z = sc.start.position_ned_m
        assert reg["x_m"][0] <= x <= reg["x_m"][1] and reg["y_m"][0] <= y <= reg["y_m"][1]
        assert reg["height_m"][0] <= -z <= reg["height_m"][1] + 1e-9
        assert abs(sc.start.yaw_rad) <= reg["abs_yaw_rad"]
        assert S.entrance_in_view(sc, reg["margin_px"])
    # they vary in what the docstring says
    for get in (lambda s: s.start.yaw_rad, lambda s: s.lighting.seed, lambda s: s.textures.seed,
                lambda s: s.camera.latency_s, lambda s: s.camera.noise_std_dn, lambda s: s.wind.gust_std_m_s,
                lambda s: s.seed):
        assert len({get(s) for s in a}) > 6
    assert len({(s.aero.ground_effect, s.aero.wall_effect, s.aero.ceiling_effect) for s in a}) > 1
    assert S.random_scenarios(0) == []


def test_resolve(tmp_path: Path):
    assert [s.name for s in S.resolve("paper")] == [f"paper-{k}" for k in range(1, 7)]
    assert S.resolve("random", trials=4, seed=2) == S.random_scenarios(4, 2)
    three = S.resolve("paper-2", trials=3, seed=10)
    assert [s.name for s in three] == ["paper-2#0", "paper-2#1", "paper-2#2"]
    assert len({s.seed for s in three}) == 3
    assert all(dataclasses.replace(s, name="x", seed=0) == dataclasses.replace(three[0], name="x", seed=0)
               for s in three)
    p = S.save(dataclasses.replace(S.builtin("paper-5")[0], name="mine"), tmp_path / "mine.toml")
    assert S.resolve(str(p))[0].name == "mine"
    with pytest.raises(ConfigError, match="does not exist"):
        S.resolve(str(tmp_path / "missing.toml"))
    with pytest.raises(ConfigError):
        S.resolve("paper", trials=0)


def test_packaged_scenario_files_load():
    files = sorted(Path(S.__file__).parent.glob("*.toml"))
    assert files, "no packaged scenarios"
    for f in files:
        sc = S.load(f)
        assert S.builtin(f.stem) == [sc]
        assert S.entrance_in_view(sc)


OLD_LAYOUT = """name = "old"
[box]
front_x_m = 3.2
yaw_rad = 0.1
[box.box]
width_m = 0.8
depth_m = 1.1
[box.window]
width_m = 0.5
height_m = 0.3
"""


def test_the_old_box_box_layout_still_loads_with_a_note(tmp_path: Path, caplog):
    with caplog.at_level("WARNING", logger="sitl.scenarios.schema"):
        old = S.loads(OLD_LAYOUT, source="old.toml")
    assert "old.toml has the old scenario layout" in caplog.text
    flat = S.loads('name = "old"\n[box]\nfront_x_m = 3.2\nyaw_rad = 0.1\nwidth_m = 0.8\ndepth_m = 1.1\n'
                   '[window]\nwidth_m = 0.5\nheight_m = 0.3\n')
    assert old == flat
    assert (old.box.width_m, old.box.depth_m, old.box.height_m, old.window.width_m) == (0.8, 1.1, 0.75, 0.5)
    assert old.box.shape == Box(0.8, 0.75, 1.1, 0.01)
    caplog.clear()
    p = S.save(old, tmp_path / "new.toml")               # rewritten flat: no note any more
    assert "[box.box]" not in p.read_text() and "[window]" in p.read_text()
    assert S.load(p) == old and "old scenario layout" not in caplog.text


def test_random_draws_are_those_of_before_the_split():
    # Pinned values of random_scenarios(50, seed=1) (the baseline sweep): same seed, same flights.
    r = S.random_scenarios(50, seed=1)
    assert (r[0].seed, r[0].start.position_ned_m, r[0].start.yaw_rad) == (1438829741, (0.018, 0.649, -0.324),
                                                                          -0.1799)
    assert (r[0].camera.latency_s, r[0].lighting.seed, r[0].textures.seed, r[0].wind.gust_std_m_s) == \
        (0.118, 604217387, 326292533, 0.018)
    assert (r[49].seed, r[49].start.position_ned_m, r[49].lighting.seed, r[49].aero.wall_effect) == \
        (738018724, (-0.184, 0.868, -0.552), 2040786065, False)
