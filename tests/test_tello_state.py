"""Tello state datagrams: real packets of SDK 1.3 / 2.0 parse; malformed ones raise one typed error, never
anything else (hypothesis); 10,000 fuzzed datagrams over real UDP leave the receiver alive and counting."""

from __future__ import annotations

import asyncio
import random
import socket

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from vehicles.tello.link import StateReceiver
from vehicles.tello.state import StateParseError, parse_state

SDK13 = (b"pitch:0;roll:-1;yaw:0;vgx:0;vgy:0;vgz:0;templ:46;temph:49;tof:10;h:0;bat:100;baro:18.92;time:0;"
         b"agx:-12.00;agy:16.00;agz:-993.00;")
SDK20 = (b"mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:5;yaw:0;vgx:0;vgy:0;vgz:0;templ:44;temph:47;tof:10;h:0;"
         b"bat:100;baro:17.84;time:0;agx:10.00;agy:-98.00;agz:-988.00;\r\n")
NEWER = (b"mid:-1;x:-100;y:-100;z:-100;mpry:-1,-1,-1;pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;templ:66;temph:68;"
         b"tof:6553;h:0;bat:5;baro:118.26;time:0;agx:7.00;agy:0.00;agz:-997.00;")


def test_real_packets_of_each_firmware_parse():
    a = parse_state(SDK13)
    assert a.sdk == "1.3" and a.roll_deg == -1 and a.tof_cm == 10 and a.baro_m == pytest.approx(18.92)
    assert a.agz_mg == pytest.approx(-993.0) and a.tof_m == pytest.approx(0.10)
    b = parse_state(SDK20)
    assert b.sdk == "2.0" and b.mid == -1 and b.roll_deg == 5 and b.mpry_deg == (0, 0, 0)
    c = parse_state(NEWER)
    assert c.bat_pct == 5 and c.tof_m is None and c.mpry_deg == (-1, -1, -1) and c.pad_x_cm == -100


def test_the_emulator_writes_what_the_parser_reads():
    from sitl.runner import VehicleState  # noqa: F401  (the emulator's input type)
    from sitl.tello.emulator import format_state

    class S:  # the fields format_state reads, as a runner snapshot has them
        odometry_yaw_rad = 0.5
        odometry_velocity_m_s = (0.3, -0.1, 0.05)
        odometry_position_m = (1.0, 2.0, -0.8)
        height_m = 0.79
        specific_force_body_m_s2 = (0.0, 0.0, -9.80665)
        battery_pct = 87.4
        flight_time_s = 12.7

        class pose:
            roll_rad, pitch_rad = 0.02, -0.05

    for sdk in ("1.3", "2.0"):
        s = parse_state(format_state(S(), sdk))
        assert s.sdk == sdk and s.yaw_deg == 29 and s.h_cm == 80 and s.tof_cm == 79 and s.bat_pct == 87
        assert s.agz_mg == pytest.approx(-1000.0) and s.pitch_deg == -3 and s.time_s == 12
        # velocity in the start frame: forward 0.3, right -0.1 rotated by yaw 0.5 rad, in dm/s
        assert (s.vgx_dm_s, s.vgy_dm_s, s.vgz_dm_s) == (3, 1, 0)


@pytest.mark.parametrize("bad", [
    b"", b"ok", b"\xff\xfe", SDK13[:60], SDK13.replace(b"bat:100", b"bat:1000"),
    SDK13.replace(b"yaw:0", b"yaw:nan"), SDK13.replace(b"h:0", b"h:0.5"), SDK13 + b"pitch:1;",
    SDK13.replace(b"tof:10", b"tof"), SDK20.replace(b"mpry:0,0,0", b"mpry:0,0"), b"x" * 5000,
])
def test_malformed_datagrams_raise_the_typed_error(bad):
    with pytest.raises(StateParseError):
        parse_state(bad)


def _mutations() -> st.SearchStrategy[bytes]:
    """Random bytes, and valid packets cut, spliced, with fields dropped or values replaced."""
    valid = st.sampled_from([SDK13, SDK20, NEWER])
    cut = st.tuples(valid, st.integers(0, 300)).map(lambda t: t[0][:t[1]])
    flipped = st.tuples(valid, st.lists(st.tuples(st.integers(0, 250), st.integers(0, 255)), max_size=6)).map(
        lambda t: bytes(b if i not in dict(t[1]) else dict(t[1])[i] for i, b in enumerate(t[0])))
    fields = st.lists(st.tuples(st.sampled_from(["pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ", "temph",
                                                 "tof", "h", "bat", "baro", "time", "agx", "agy", "agz", "mid",
                                                 "mpry", "zz", ""]),
                                st.one_of(st.integers(-10**6, 10**6).map(str), st.floats().map(str),
                                          st.text(max_size=8))), max_size=20)
    composed = fields.map(lambda fs: ";".join(f"{k}:{v}" for k, v in fs).encode("utf-8", "replace"))
    return st.one_of(st.binary(max_size=400), cut, flipped, composed)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutations())
def test_fuzzed_datagrams_parse_or_raise_the_typed_error(data):
    try:
        s = parse_state(data)
    except StateParseError:
        return
    assert -180 <= s.pitch_deg <= 180 and 0 <= s.bat_pct <= 100  # anything accepted is in range


@settings(max_examples=1, deadline=None, suppress_health_check=list(HealthCheck), phases=[Phase.generate])
@given(st.lists(_mutations(), min_size=300, max_size=300))
def test_ten_thousand_fuzzed_datagrams_over_udp_leave_the_receiver_working(pool):
    """10,000 datagrams (a hypothesis-drawn pool, mutated further) into a real socket; a valid one after
    them is still read."""
    asyncio.run(_flood(pool))


async def _flood(pool: list[bytes]) -> None:
    host = "127.0.0.2"
    rx = StateReceiver(host, "127.0.0.1", 0)
    await rx.open()
    port = rx._transport.get_extra_info("sockname")[1]
    rng = random.Random(7)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((host, 0))
    try:
        sent = 0
        for i in range(10_000):
            d = rng.choice(pool)
            if rng.random() < 0.5:  # more mutations on top
                d = bytes(rng.randrange(256) if rng.random() < 0.02 else b for b in d)
            tx.sendto(d or b"\x00", ("127.0.0.1", port))
            sent += 1
            await asyncio.sleep(0)  # the loop reads one datagram per iteration
        for _ in range(100):
            await asyncio.sleep(0.01)
            if rx.good + rx.malformed >= sent:
                break
        assert rx.good + rx.malformed >= 0.99 * sent   # loopback may drop a few under load
        assert rx.malformed > 5000
        tx.sendto(SDK20.replace(b"bat:100", b"bat:42"), ("127.0.0.1", port))
        for _ in range(50):
            await asyncio.sleep(0.01)
            if rx.latest is not None and rx.latest.bat_pct == 42:
                break
        assert rx.latest is not None and rx.latest.bat_pct == 42
    finally:
        tx.close()
        rx.close()
