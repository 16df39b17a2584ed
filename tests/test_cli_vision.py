"""`companion detect` and `companion bench` from the command line."""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import cv2
import pytest

from companion.config import PAPER_CAMERA
from sitl import synthetic as S


def _run_module(name: str, argv: list[str], capsys) -> tuple[int, str, str]:
    """Run one sub-command module the way companion.cli wires it (works whatever the other commands)."""
    mod = importlib.import_module(f"companion.commands.{name}")
    p = argparse.ArgumentParser(prog=f"companion {name}")
    mod.add_arguments(p)
    code = mod.run(p.parse_args(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("imgs")
    sc = S.random_outside_scene(21, pose=S.ViewPose(distance_m=1.5, yaw_deg=12.0))
    found = d / "entrance.png"
    cv2.imwrite(str(found), sc.image)
    empty = d / "empty.png"
    cv2.imwrite(str(empty), S.random_empty_scene(4).image)
    big = d / "entrance_640.jpg"
    cam = PAPER_CAMERA.scaled(640, 480)
    sc640 = S.random_outside_scene(24, cam, pose=S.ViewPose(distance_m=2.0, yaw_deg=-8.0))
    cv2.imwrite(str(big), sc640.image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    broken = d / "broken.png"
    broken.write_bytes(b"not a png")
    return {"found": (str(found), sc), "empty": str(empty), "big": (str(big), sc640), "broken": str(broken)}


def test_detect_json(images, capsys):
    path, sc = images["found"]
    code, out, _ = _run_module("detect", [path, images["empty"], "--json"], capsys)
    assert code == 0
    lines = [json.loads(line) for line in out.strip().splitlines()]
    assert [rec["image"] for rec in lines] == [path, images["empty"]]
    rec = lines[0]
    assert rec["found"] is True and rec["source"] == "contour"
    assert abs(rec["center_px"][0] - sc.center_px[0]) < 0.5 and abs(rec["center_px"][1] - sc.center_px[1]) < 0.5
    assert abs(rec["depth_m"] - 1.5) < 0.03
    assert rec["yaw_error_px"] < 0  # camera turned right: yaw left
    assert len(rec["corners_px"]) == 4 and "pose" in rec and "depth_width_m" in rec
    assert lines[1] == {"image": images["empty"], "found": False}


def test_detect_scales_the_camera_to_the_image(images, capsys):
    path, sc = images["big"]
    code, out, _ = _run_module("detect", [path, "--json"], capsys)
    rec = json.loads(out)
    assert code == 0 and rec["found"]
    assert abs(rec["center_px"][0] - sc.center_px[0]) < 1.0 and abs(rec["depth_m"] - 2.0) < 0.05


def test_detect_unreadable_file_is_reported_not_raised(images, capsys):
    path, _ = images["found"]
    code, out, _ = _run_module("detect", [images["broken"], path, "--json"], capsys)
    assert code == 1
    recs = [json.loads(line) for line in out.strip().splitlines()]
    assert recs[0]["image"] == images["broken"] and recs[0]["found"] is False and "error" in recs[0]
    assert recs[1]["found"] is True


def test_detect_human_output_and_intrinsics(images, capsys, tmp_path):
    path, _ = images["found"]
    code, out, _ = _run_module("detect", [path, images["empty"]], capsys)
    assert code == 0
    assert "entrance at" in out and "depth" in out and "no entrance" in out
    # focal length doubled by hand: the depth doubles
    code, out, _ = _run_module("detect", [path, "--json", "--fx", "932", "--fy", "934"], capsys)
    rec = json.loads(out)
    assert rec["found"] is False or abs(rec["depth_m"] - 3.0) < 0.1
    cfg = tmp_path / "cam.toml"
    cfg.write_text("[camera]\nfx = 466.0\nfy = 467.0\ncx = 247.0\ncy = 174.0\n")
    code, out, _ = _run_module("detect", [path, "--json", "--config", str(cfg)], capsys)
    assert json.loads(out)["found"] is True


def test_bench_json_small(capsys):
    code, out, _ = _run_module("bench", ["--json", "--frames", "4", "--repeats", "1"], capsys)
    assert code == 0
    res = json.loads(out)
    assert res["image_size"] == [480, 360] and res["threads"] == 1
    p1, p2 = res["part1"], res["part2"]
    assert p1["median_ms"] > 0 and p1["found"] >= 3 and p1["wrong"] == 0
    for name in ("tracked", "sift_only", "sift_prior", "auto_prior", "plain"):
        assert p2[name]["median_ms"] > 0 and p2[name]["found"] >= 3
        assert p2[name]["center_error_px_median"] < 2.0
    assert p2["speedup"] > 1.0
    pc = res["part1_cluttered"]
    assert pc["median_ms"] > 0 and pc["empty_frames"] == 4 and pc["frames"] == 4
    assert pc["found"] >= 2 and pc["wrong"] == 0 and pc["false_positives"] <= 1
    pn = res["part1_no_entrance"]  # timed apart from the frames with the entrance
    assert pn["median_ms"] > 0 and pn["frames"] == 4 and pn["false_positives"] == pc["false_positives"]
    assert set(res["meets_targets"]) == {"part1_ms", "part1_cluttered_ms", "part2_ms", "part2_speedup"}


def test_through_the_installed_command(images):
    path, _ = images["found"]
    r = subprocess.run([sys.executable, "-m", "companion", "detect", path, images["broken"], "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    recs = [json.loads(line) for line in r.stdout.strip().splitlines()]
    assert recs[0]["found"] is True and "error" in recs[1]
    assert "Traceback" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "companion", "bench", "--json", "--frames", "3", "--repeats", "1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["part1"]["median_ms"] > 0
