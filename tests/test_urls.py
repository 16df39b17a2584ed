"""Vehicle URLs: the scheme picks the backend; unknown schemes and bad options are refused clearly."""

from __future__ import annotations

import pytest

from companion.errors import ConfigError
from vehicles import urls


def test_split_url_forms():
    assert urls.split_url("sim") == ("sim", "", {})
    assert urls.split_url("sim:paper-2") == ("sim", "paper-2", {})
    assert urls.split_url("tello") == ("tello", "", {})
    assert urls.split_url("tello://127.0.0.2:18889?state_port=18890") == \
        ("tello", "127.0.0.2:18889", {"state_port": "18890"})
    assert urls.split_url("TELLO://h") == ("tello", "h", {})


def test_unknown_scheme_lists_the_known_ones():
    with pytest.raises(ConfigError) as err:
        urls.open_vehicle("bogus://x")
    text = str(err.value)
    assert "bogus" in text and "sim:" in text and "tello:" in text


@pytest.mark.parametrize("url", ["", "   ", "sim:paper-1?=&&"])
def test_bad_urls_are_refused(url):
    with pytest.raises(ConfigError):
        urls.open_vehicle(url)


def test_sim_scheme_builds_a_sim_vehicle_and_refuses_unknown_options():
    v = urls.open_vehicle("sim:paper-3?realtime=1")
    assert v.name == "sim paper-3" and v.realtime is True
    assert urls.open_vehicle("sim").name == "sim paper-1"
    with pytest.raises(ConfigError, match="unknown option"):
        urls.open_vehicle("sim:paper-1?speed=3")
    with pytest.raises(ConfigError, match="realtime"):
        urls.open_vehicle("sim?realtime=maybe")
    with pytest.raises(ConfigError, match="camera"):
        urls.open_vehicle("sim", camera="/dev/video0")


def test_a_registered_scheme_is_found_lazily(monkeypatch):
    monkeypatch.setitem(urls.SCHEMES, "dummy", urls.Scheme("tests.test_urls:_dummy_factory", "dummy"))
    got = urls.open_vehicle("dummy://here?a=1", config="cfg", b=2)
    assert got == ("here", None, "cfg", {"a": "1", "b": 2})


def test_a_scheme_whose_backend_cannot_be_imported_says_what_to_install(monkeypatch):
    monkeypatch.setitem(urls.SCHEMES, "nope", urls.Scheme("vehicles.no_such_backend:f", "nope"))
    with pytest.raises(ConfigError, match="install"):
        urls.open_vehicle("nope://x")


def _dummy_factory(rest, *, camera=None, config=None, **options):
    return (rest, camera, config, options)


def test_tello_scheme_parses_host_port_and_options():
    v = urls.open_vehicle("tello://127.0.0.2:18889?state_port=18890&video_port=11112&local_host=127.0.0.1")
    s = v.settings
    assert (s.host, s.command_port, s.state_port, s.video_port, s.local_host) == \
        ("127.0.0.2", 18889, 18890, 11112, "127.0.0.1")
    d = urls.open_vehicle("tello").settings
    assert (d.host, d.command_port, d.state_port, d.video_port) == ("192.168.10.1", 8889, 8890, 11111)
    assert urls.open_vehicle("tello://10.0.0.5").settings.host == "10.0.0.5"
    with pytest.raises(ConfigError, match="unknown option"):
        urls.open_vehicle("tello?bogus=1")
    with pytest.raises(ConfigError, match="port"):
        urls.open_vehicle("tello://h:99999")
    with pytest.raises(ConfigError, match="camera"):
        urls.open_vehicle("tello", camera="/dev/video0")
