"""`companion fly` flies the same mission as `companion sim`, on a vehicle named by URL."""

from __future__ import annotations

import json

import pytest

from companion.cli import main


@pytest.mark.slow
def test_fly_sim_url_flies_the_whole_mission(tmp_path, capsys):
    code = main(["fly", "--vehicle", "sim:paper-1", "--json", "--no-video", "--out", str(tmp_path / "f")])
    report = json.loads(capsys.readouterr().out)
    assert code == 0, report
    assert report["success"] is True and report["collisions"] == 0 and report["passed_through"] is True
    assert report["vehicle"] == "sim paper-1" and report["phase"] == "LAND"
    saved = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert saved["success"] is True and saved["collisions"] == 0
    assert (tmp_path / "f" / "log.jsonl").stat().st_size > 0


def test_fly_unknown_scheme_is_a_clear_error(capsys):
    code = main(["fly", "--vehicle", "ftp://drone", "--json"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown vehicle URL scheme 'ftp'" in err and "tello:" in err
