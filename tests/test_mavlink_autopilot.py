"""The scripted autopilot's protocol, checked from an independent pymavlink ground station on loopback."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from companion.errors import ConfigError
from sitl.faults import FaultSpec
from sitl.mavlink import AutopilotServer, Faults, load_key
from sitl.mavlink.flavours import ARDUPILOT, PX4
from tests.mavlink_helpers import Client, free_udp_port, mavlink

C = mavlink


@pytest.fixture(params=["px4", "ardupilot"])
async def pair(request):
    port = free_udp_port()
    client = Client(port)
    server = AutopilotServer(request.param, "paper-1", target=("127.0.0.1", port))
    await server.start()
    try:
        yield server, client
    finally:
        await server.stop()
        client.close()


async def test_heartbeat_names_the_autopilot_and_mode(pair):
    server, client = pair
    hb = await client.heartbeat()
    assert hb is not None and hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    fl = server.autopilot.flavour
    assert hb.autopilot == fl.autopilot and hb.type == C.MAV_TYPE_QUADROTOR
    assert hb.base_mode & C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == fl.custom_mode(fl.boot_mode)


async def test_commands_are_acked_with_realistic_results(pair):
    server, client = pair
    await client.heartbeat()
    assert await client.ack(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 1.0) == C.MAV_RESULT_DENIED  # disarmed
    assert await client.ack(C.MAV_CMD_DO_FLIP if hasattr(C, "MAV_CMD_DO_FLIP") else 31000) == C.MAV_RESULT_UNSUPPORTED
    assert await client.ack(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == C.MAV_RESULT_ACCEPTED
    ver = await client.recv("AUTOPILOT_VERSION")
    assert ver is not None and ver.capabilities & C.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    assert await client.ack(C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION) == C.MAV_RESULT_ACCEPTED
    assert await client.recv("HOME_POSITION") is not None
    assert await client.ack(C.MAV_CMD_REQUEST_MESSAGE, 9999) == C.MAV_RESULT_UNSUPPORTED
    assert await client.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    hb = await client.recv("HEARTBEAT", condition=lambda m: m.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.system_status == C.MAV_STATE_ACTIVE


async def test_message_interval_is_honoured(pair):
    server, client = pair
    await client.heartbeat()
    assert await client.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / 20) == \
        C.MAV_RESULT_ACCEPTED
    await client.recv("LOCAL_POSITION_NED")
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < 1.5:
        if await client.recv("LOCAL_POSITION_NED", 0.5) is not None:
            n += 1
    assert 20 * 1.5 * 0.75 <= n <= 20 * 1.5 * 1.25
    assert await client.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1) == \
        C.MAV_RESULT_ACCEPTED
    await asyncio.sleep(0.2)
    assert await client.recv("LOCAL_POSITION_NED", 0.5) is None
    # a message it cannot stream is refused, as ArduPilot does
    assert await client.ack(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_ALTITUDE, 1e5) == C.MAV_RESULT_DENIED


async def test_ardupilot_streams_only_heartbeats_until_asked():
    port = free_udp_port()
    client = Client(port)
    async with AutopilotServer("ardupilot", "paper-1", target=("127.0.0.1", port)):
        assert await client.heartbeat() is not None
        assert await client.recv(["ATTITUDE", "LOCAL_POSITION_NED", "SYS_STATUS"], 1.5) is None
    client.close()


async def _fly_with_setpoints(server, client, flavour):
    """Arm, take off, switch to the offboard mode with a setpoint stream, fly forward 0.5 m/s."""
    ap = server.autopilot
    await client.heartbeat()
    if flavour is ARDUPILOT:
        assert await client.ack(C.MAV_CMD_DO_SET_MODE, 1, 4) == C.MAV_RESULT_ACCEPTED
    assert await client.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    assert await client.ack(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 1.0) == C.MAV_RESULT_ACCEPTED
    t_end = time.monotonic() + 8
    while ap.landed_state != C.MAV_LANDED_STATE_IN_AIR and time.monotonic() < t_end:
        await asyncio.sleep(0.05)
    assert ap.landed_state == C.MAV_LANDED_STATE_IN_AIR
    if flavour is PX4:
        assert await client.ack(C.MAV_CMD_DO_SET_MODE, 129, 6, 0) == C.MAV_RESULT_DENIED  # no stream yet
    for _ in range(10):
        client.velocity_body(0.5)
        await asyncio.sleep(0.05)
    if flavour is PX4:
        assert await client.ack(C.MAV_CMD_DO_SET_MODE, 129, 6, 0) == C.MAV_RESULT_ACCEPTED
    for _ in range(30):
        client.velocity_body(0.5)
        await asyncio.sleep(0.05)
    v = server.autopilot.pose().velocity_ned_m_s
    assert v[0] > 0.3, f"not flying forward: {v}"


async def test_failsafes_when_the_setpoints_stop(pair):
    """PX4: leaves OFFBOARD for AUTO_LOITER after 1 s; ArduPilot: stops after 3 s and stays GUIDED."""
    server, client = pair
    ap, fl = server.autopilot, server.autopilot.flavour
    await _fly_with_setpoints(server, client, fl)
    t_silent = ap.last_setpoint_s
    t_end = time.monotonic() + 5
    while time.monotonic() < t_end and not any("failsafe" in e for _, e in ap.events):
        await asyncio.sleep(0.02)
    t_fs = next(t for t, e in ap.events if "failsafe" in e)
    delay = t_fs - t_silent
    assert fl.offboard_loss_s <= delay <= fl.offboard_loss_s + 0.15
    assert ap.mode == (fl.hold_mode if fl is PX4 else "GUIDED")
    await asyncio.sleep(2.0)
    speed = math.hypot(*server.autopilot.pose().velocity_ned_m_s[:2])
    assert speed < 0.1, f"still moving at {speed:.2f} m/s 2 s after the failsafe"


async def test_setpoints_outside_guided_are_ignored_by_ardupilot():
    port = free_udp_port()
    client = Client(port)
    async with AutopilotServer("ardupilot", "paper-1", target=("127.0.0.1", port)) as server:
        await client.heartbeat()
        assert await client.ack(C.MAV_CMD_DO_SET_MODE, 1, 4) == C.MAV_RESULT_ACCEPTED
        assert await client.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
        assert await client.ack(C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.0) == C.MAV_RESULT_ACCEPTED
        await asyncio.sleep(3.0)
        assert await client.ack(C.MAV_CMD_DO_SET_MODE, 129, 5) == C.MAV_RESULT_ACCEPTED  # LOITER
        for _ in range(20):
            client.velocity_body(0.8)
            await asyncio.sleep(0.05)
        assert abs(server.autopilot.pose().velocity_ned_m_s[0]) < 0.05
        assert server.autopilot.setpoint is None
    client.close()


async def test_signing_rejects_unsigned_and_accepts_signed_commands():
    key = load_key("00" * 16 + "ab" * 16)
    port = free_udp_port()
    unsigned = Client(port)
    async with AutopilotServer("px4", "paper-1", target=("127.0.0.1", port), signing_key=key) as server:
        assert await unsigned.heartbeat() is not None  # its frames are signed, pymavlink still parses them
        assert await unsigned.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout_s=1.0) is None
        assert server.link.stats.rejected_unsigned >= 1 and not server.autopilot.armed
        unsigned.close()
        signed = Client(port, signing_key=key)
        assert await signed.heartbeat() is not None  # learn the autopilot's address
        assert await signed.ack(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
        hb = await signed.heartbeat()
        assert hb is not None and signed.conn.mav.signing.goodsig_count > 0
        assert server.autopilot.armed
        signed.close()


async def test_fault_injection_drops_and_delays():
    port = free_udp_port()
    client = Client(port)
    faults = Faults(outgoing=FaultSpec(loss=0.5, delay_s=0.2), seed=3)
    async with AutopilotServer("px4", "paper-1", target=("127.0.0.1", port), faults=faults) as server:
        t0 = time.monotonic()
        await client.recv("ATTITUDE", 3.0)
        assert time.monotonic() - t0 >= 0.2
        await asyncio.sleep(1.0)
        st = server.link.stats
        assert 0.35 < st.dropped_out / (st.dropped_out + st.sent) < 0.65
    client.close()


async def test_incoming_faults_drop_corrupt_and_duplicate_but_commands_get_through():
    port = free_udp_port()
    client = Client(port)
    faults = Faults(incoming=FaultSpec(loss=0.3, corrupt=0.3, duplicate=0.3), seed=5)
    async with AutopilotServer("px4", "paper-1", target=("127.0.0.1", port), faults=faults) as server:
        await client.heartbeat(3.0)
        for _ in range(60):
            client.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        await asyncio.sleep(0.3)
        st = server.link.stats
        assert 8 <= st.dropped_in <= 30          # 30 % of 60 lost
        assert st.bad_frames >= 5                 # corrupted frames counted, never raised
        # an ARM command still gets through the lossy link (the client re-sends as MAVSDK does)
        assert await client.ack(400, 1.0, timeout_s=5.0) == 0
    client.close()


def test_bad_fault_and_key_values_are_refused():
    with pytest.raises(ConfigError, match="loss must be in 0..1"):
        Faults.symmetric(loss=1.5)
    with pytest.raises(ValueError):
        load_key("abc")
