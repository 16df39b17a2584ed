"""`companion replay` on a plain camera video and `companion plot` on a flight log (no flight needed)."""

from __future__ import annotations

import argparse
import importlib
import json

import av
import numpy as np
import pytest

from companion.errors import PassageError
from companion.flightlog import read_log
from sitl import synthetic as S


def _run(name: str, argv: list[str], capsys) -> tuple[int, str]:
    mod = importlib.import_module(f"companion.commands.{name}")
    p = argparse.ArgumentParser(prog=f"companion {name}")
    mod.add_arguments(p)
    code = mod.run(p.parse_args(argv))
    return code, capsys.readouterr().out


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """A camera video (H.264 at high quality) of six views of the entrance, each held for 3 frames."""
    path = tmp_path_factory.mktemp("video") / "tello.mp4"
    scenes = [S.random_outside_scene(seed, distractors=0, degrade_strength=0.3) for seed in range(6)]
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=30,
                                options={"crf": "12"})
        stream.width, stream.height, stream.pix_fmt = 480, 360, "yuv420p"
        for s in scenes:
            for _ in range(3):
                for packet in stream.encode(av.VideoFrame.from_ndarray(s.image, format="bgr24")):
                    out.mux(packet)
        for packet in stream.encode():
            out.mux(packet)
    return path, scenes


def test_replay_of_a_video_finds_the_entrance_and_computes_commands(video, tmp_path, capsys):
    path, scenes = video
    code, out = _run("replay", [str(path), "--out", str(tmp_path / "r"), "--json"], capsys)
    summary = json.loads(out)
    assert code == 0 and summary["kind"] == "video" and summary["frames"] == 18
    rows = read_log(tmp_path / "r" / "log.jsonl")
    assert len(rows) == 18 and all(r["phase"] == "ALIGN" for r in rows)
    found = [(i, r) for i, r in enumerate(rows) if r.get("obs")]
    assert len(found) >= 15, summary
    for i, r in found:  # the detection is the scene's entrance, through the video's compression
        truth = scenes[i // 3].center_px
        assert np.hypot(r["obs"]["center_px"][0] - truth[0], r["obs"]["center_px"][1] - truth[1]) < 1.5
        assert set(r["cmd"]) == {"forward_m_s", "right_m_s", "down_m_s", "yaw_rate_deg_s"}
    # open loop: the vertical command closes the vertical error (entrance below -> go down); a scene's
    # first frames place the entrance elsewhere than the last scene's: the track rejects them (unseen)
    taken = [r for _, r in found if r["z_error_m"] is not None]
    assert len(taken) >= 6, len(taken)
    for r in taken:
        if abs(r["z_error_m"]) > 0.03:
            assert np.sign(r["cmd"]["down_m_s"]) == np.sign(r["z_error_m"])
    assert (tmp_path / "r" / "video.mp4").stat().st_size > 10_000
    assert (tmp_path / "r" / "plots.png").stat().st_size > 10_000


def test_replay_refuses_what_it_cannot_read(tmp_path, capsys):
    (tmp_path / "flight").mkdir()
    with pytest.raises(PassageError, match="no flight.mcap"):
        _run("replay", [str(tmp_path / "flight")], capsys)
    bad = tmp_path / "junk.mp4"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(PassageError, match="cannot read"):
        _run("replay", [str(bad)], capsys)
    with pytest.raises(PassageError, match="does not exist"):
        _run("replay", [str(tmp_path / "missing.mcap")], capsys)


def test_plot_redraws_the_flight_plots(video, tmp_path, capsys):
    path, _ = video
    _run("replay", [str(path), "--out", str(tmp_path / "r"), "--no-video", "--json"], capsys)
    (tmp_path / "r" / "plots.png").unlink()
    code, out = _run("plot", [str(tmp_path / "r"), "--json"], capsys)
    assert code == 0 and json.loads(out) == {"plot": str(tmp_path / "r" / "plots.png"), "rows": 18}
    assert (tmp_path / "r" / "plots.png").stat().st_size > 10_000
    with pytest.raises(PassageError, match="not a flight"):
        _run("plot", [str(tmp_path / "nothing")], capsys)
