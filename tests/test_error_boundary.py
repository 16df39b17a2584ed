"""The error boundary of issue 12: every input it lists gives one line naming the problem, the right exit
code and no traceback; batch commands report each bad item and go on; degenerate values are refused
where they are made; every deliberate error is a PassageError."""

import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from companion.cli import main
from companion.config import MissionConfig, Window
from companion.errors import InvalidArgument, PassageError, VisionInputError

ROOT = Path(__file__).resolve().parents[1]


def run_cli(capsys, *argv):
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width`` x ``height`` pixels (its data is a few bytes)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 31)) + chunk(b"IEND", b"")


# -- companion sim: checked before the world is built ----------------------------------------------
def test_config_that_is_a_folder(capsys, tmp_path):
    rc, _, err = run_cli(capsys, "sim", "--config", str(tmp_path), "--out", str(tmp_path / "f"))
    assert rc == 2 and "is a folder, not a TOML file" in one_error_line(err)


def test_config_that_is_not_utf8(capsys, tmp_path):
    bad = tmp_path / "mission.toml"
    bad.write_bytes(b"[camera]\nfx = 466 # \xff\xfe latin-1 \xe9\n")
    rc, _, err = run_cli(capsys, "sim", "--config", str(bad), "--out", str(tmp_path / "f"))
    assert rc == 2 and "is not UTF-8 text" in one_error_line(err)


def test_negative_seed(capsys, tmp_path):
    rc, _, err = run_cli(capsys, "sim", "--scenario", "random", "--seed", "-1", "--out", str(tmp_path / "f"))
    assert rc == 2 and "--seed must be a whole number in 0 .. 2**63-1, got -1" in one_error_line(err)


@pytest.mark.parametrize("flag, value", [("--trials", "0"), ("--jobs", "0")])
def test_impossible_counts(capsys, tmp_path, flag, value):
    rc, _, err = run_cli(capsys, "sim", flag, value, "--out", str(tmp_path / "f"))
    assert rc == 2 and f"{flag} must be >= 1" in one_error_line(err)


def test_out_where_no_folder_can_be_made_fails_before_the_world_is_built(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    code = ("import sys; from companion.cli import main; rc = main(sys.argv[1:]); "
            "print('world built' if 'sitl.world' in sys.modules else 'no world', rc)")
    for out, why in ((blocker, "a file of that name is in the way"),
                     (blocker / "sub", "a part of the path is a file")):
        p = subprocess.run([sys.executable, "-c", code, "sim", "--out", str(out)], capture_output=True, text=True,
                           cwd=tmp_path, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=120)
        assert p.stdout.split() == ["no", "world", "2"], (p.stdout, p.stderr)
        assert why in one_error_line(p.stderr)


# -- companion detect: each bad image reported, the batch goes on -----------------------------------
def test_detect_reports_each_bad_image_and_goes_on(capsys, tmp_path):
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.full((360, 480, 3), 180, np.uint8))
    huge = tmp_path / "huge.png"
    huge.write_bytes(png_header(100_000, 100_000))
    tiny, wide = tmp_path / "tiny.png", tmp_path / "wide.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1, 3), np.uint8))
    cv2.imwrite(str(wide), np.zeros((100, 12000, 3), np.uint8))
    folder = tmp_path / "folder"
    folder.mkdir()
    paths = [huge, tiny, wide, folder, tmp_path / "missing.png", good]
    rc, out, err = run_cli(capsys, "detect", "--json", *map(str, paths))
    assert rc == 1 and "Traceback" not in err
    lines = [json.loads(line) for line in out.strip().splitlines()]
    assert [line["image"] for line in lines] == list(map(str, paths))  # one line per image, in order
    why = [line.get("error") for line in lines]
    assert "more pixels than OpenCV will decode" in why[0]
    assert "1 x 1 pixels" in why[1] and "12000 x 100 pixels" in why[2]
    assert why[3] == "is a folder, not an image file" and why[4] == "no such file"
    assert why[5] is None and lines[5]["found"] is False  # the good image still ran
    rc, out, err = run_cli(capsys, "detect", str(tiny), str(good))  # text mode: errors on stderr, one each
    assert rc == 1 and out.strip() == f"{good}: no entrance"
    assert err.strip() == f"{tiny}: error: the image is 1 x 1 pixels; the detector takes 8 .. 10000 pixels per side"


# -- companion bench ----------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [["--frames", "0"], ["--repeats", "0"], ["--frames", "1"]])
def test_bench_ranges(capsys, argv):
    rc, out, err = run_cli(capsys, "bench", *argv)
    assert rc == 2 and out == "" and "need --frames >= 2 and --repeats >= 1" in one_error_line(err)


# -- values refused where they are made -------------------------------------------------------------
@pytest.mark.parametrize("value", [True, False, float("nan"), "1", None])
def test_body_velocity_refuses_what_is_not_a_number(value):
    from vehicles.base import BodyVelocity

    with pytest.raises(InvalidArgument, match="must be a finite number"):
        BodyVelocity(value)
    with pytest.raises(InvalidArgument):
        BodyVelocity(0.0, 0.0, 0.0, value)


def _reference():
    from sitl import synthetic as S
    from companion.config import CameraModel

    world = S.inside_world(3, Window())
    ref = world.render(S.REFERENCE_POSE, camera=CameraModel())
    return ref.image, np.asarray(ref.corners_px, dtype=float)


@pytest.mark.parametrize("name, corners, why", [
    ("all equal", [[200.0, 150.0]] * 4, "sides down to 0.0 px"),
    ("collinear", [[100.0, 150.0], [200.0, 150.0], [300.0, 150.0], [400.0, 150.0]], "area of 0 px^2"),
    ("one pixel", [[200.0, 150.0], [201.0, 150.0], [201.0, 151.0], [200.0, 151.0]], "sides down to 1.0 px"),
    ("dart", [[100.0, 100.0], [300.0, 100.0], [200.0, 140.0], [200.0, 300.0]], "not a convex quad"),
    ("elsewhere", [[5000.0, 5000.0], [5200.0, 5000.0], [5200.0, 5150.0], [5000.0, 5150.0]], "far outside"),
])
def test_homography_reference_corners_must_be_a_plausible_convex_quad(name, corners, why):
    from companion.vision.homography import HomographyLocator

    image, good = _reference()
    HomographyLocator(image, good)  # the real corners are accepted
    with pytest.raises(VisionInputError) as info:
        HomographyLocator(image, np.asarray(corners))
    if why is not None:
        assert why in str(info.value), str(info.value)


def test_deliberate_errors_are_passage_errors():
    from companion.config import PidGains
    from companion.control.pid import Pid
    from companion.vision.detector import WindowDetector
    from companion.vision.homography import HomographyLocator

    image, corners = _reference()
    for make in (lambda: WindowDetector(polarity="sideways"), lambda: WindowDetector(scale=5.0),
                 lambda: HomographyLocator(image, corners, method="guess"), lambda: Pid(PidGains(1.0, 0.0, 0.0), output_limit=0)):
        with pytest.raises(PassageError):
            make()


# -- the geometry fly() flies with -------------------------------------------------------------------
def test_fly_geometry_source_is_explicit_and_logged(caplog):
    import dataclasses

    from companion.mission import flown_geometry
    from sitl.scenarios import resolve
    from vehicles.sim import SimVehicle

    base = resolve("paper-1")[0]
    scenario = dataclasses.replace(base, window=Window(0.40, 0.25))
    vehicle = SimVehicle(scenario, render=False)
    try:
        config, info = flown_geometry(vehicle, MissionConfig(), "vehicle")
        assert config.window == Window(0.40, 0.25) and info["passage"] == "vehicle"
        assert info["vehicle_world_differs"] and info["window_m"] == [0.40, 0.25]
        assert "not the config's" in caplog.text
        config, info = flown_geometry(vehicle, MissionConfig(), "config")
        assert config.window == Window() and info["passage"] == "config" and info["vehicle_world_differs"]
        with pytest.raises(PassageError, match="geometry must be"):
            flown_geometry(vehicle, MissionConfig(), "guess")
    finally:
        import asyncio

        asyncio.run(vehicle.close())
