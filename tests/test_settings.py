"""One TOML config for everything: `companion config show` and `companion config check`."""

from __future__ import annotations

import argparse
import json
import tomllib

import pytest

from companion.commands import config as cmd
from companion.config import MissionConfig, load_config
from companion.errors import ConfigError
from companion.settings import Settings, check_settings, load_settings


def _run(argv, capsys):
    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    code = cmd.run(p.parse_args(argv))
    return code, capsys.readouterr().out


GOOD = """
end_action = "hold"
[camera]
fx = 920.0
fy = 918.0
cx = 480.0
cy = 362.0
width = 960
height = 720
dist = [-0.1, 0.02, 0.0, 0.0, 0.0]
[gains.y]
kp = 0.5
[vehicle]
url = "tello://192.168.10.1"
[output]
live = true
live_port = 9000
"""


def test_show_prints_every_key_and_round_trips(tmp_path, capsys):
    f = tmp_path / "mine.toml"
    f.write_text(GOOD)
    code, out = _run(["show", "--config", str(f)], capsys)
    data = tomllib.loads(out)
    assert code == 0
    assert data["camera"]["fx"] == 920.0 and data["camera"]["dist"] == [-0.1, 0.02, 0.0, 0.0, 0.0]
    assert data["gains"]["y"]["kp"] == 0.5 and data["gains"]["z"]["kp"] == pytest.approx(1.06)  # default kept
    assert data["vehicle"] == {"url": "tello://192.168.10.1", "camera": ""}
    assert data["output"]["live_port"] == 9000 and data["output"]["live_host"] == "127.0.0.1"
    assert set(data) >= {"camera", "window", "box", "airframe", "thresholds", "gains", "limits", "timeouts",
                         "end_action", "vehicle", "output"}
    again = tmp_path / "again.toml"
    again.write_text(out)
    assert load_settings(again) == load_settings(f)
    # the mission reads the same file (its [vehicle] and [output] tables are not the mission's)
    assert load_config(f).camera.fx == 920.0 and load_config(f).end_action == "hold"
    code, out = _run(["show", "--json"], capsys)
    assert json.loads(out) == Settings().to_dict() and Settings().mission == MissionConfig()


def test_check_names_every_bad_key(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text("""
speed = 3
[camera]
fx = -5
focal = 2
width = "480"
[thresholds]
d_t1_m = 1.7
[gains.yaw]
kp = "fast"
[vehicle]
url = ""
port = 1
[output]
live_port = 70000
""")
    code, out = _run(["check", str(f), "--json"], capsys)
    r = json.loads(out)
    assert code == 1 and not r["ok"]
    text = "\n".join(r["problems"])
    for key in ("speed", "camera.focal", "camera.fx", "camera.width", "gains.yaw.kp", "vehicle.port", "output.live_port",
                "d_t1_m", "vehicle.url"):
        assert key in text, (key, text)
    assert len(r["problems"]) == 9, r["problems"]
    with pytest.raises(ConfigError, match="and 8 more problems"):
        load_settings(f)
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    code, out = _run(["check", str(good)], capsys)
    assert code == 0 and out.strip().endswith("ok")
    assert check_settings(tmp_path / "missing.toml") == [f"config file {tmp_path / 'missing.toml'} does not exist"]
    (tmp_path / "broken.toml").write_text("[camera\nfx=1")
    assert "not valid TOML" in check_settings(tmp_path / "broken.toml")[0]
