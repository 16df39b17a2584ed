"""A SITL flight logged as Foxglove data: the MCAP file read back with the ``mcap`` reader, the flight
replayed from it, the live view received by a Foxglove WebSocket client while the flight goes on, and a
Part 2 reference cut from the recording flown on another start.

One real closed-loop flight (MuJoCo, rendered camera, vision, controller) for the whole module.
"""

import asyncio
import json
import socket
import struct

import pytest

pytest.importorskip("foxglove")
pytestmark = pytest.mark.slow  # one closed-loop flight for the whole module
pytest.importorskip("mcap")
websockets = pytest.importorskip("websockets")

from companion.commands.sim import fly_scenario  # noqa: E402
from companion.config import MissionConfig  # noqa: E402
from companion.flightlog import read_log  # noqa: E402
from companion.foxglove_sink import SCHEMAS  # noqa: E402
from companion.replay import mcap_summary, open_source, replay  # noqa: E402
from sitl.scenarios import resolve  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _connect(uri: str):
    for _ in range(200):  # the server starts with the flight: retry for up to ~10 s
        try:
            return await websockets.connect(uri, subprotocols=["foxglove.sdk.v1"], open_timeout=2)
        except OSError:
            await asyncio.sleep(0.05)
    raise AssertionError(f"no live view at {uri}")


async def _live_client(port: int, received: dict, stop: asyncio.Event) -> None:
    """A Foxglove WebSocket client: subscribe to the image, annotation and detection channels."""
    async with await _connect(f"ws://127.0.0.1:{port}") as ws:
        subs: dict[int, str] = {}
        wanted = {"/camera/image", "/vision/annotations", "/vision/detection"}
        deadline = asyncio.get_running_loop().time() + 120.0
        while not stop.is_set() and asyncio.get_running_loop().time() < deadline:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=0.2)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:  # the server stops when the flight ends
                break
            if isinstance(msg, str):
                data = json.loads(msg)
                received.setdefault("ops", []).append(data["op"])
                if data["op"] == "advertise":
                    new = [c for c in data["channels"] if c["topic"] in wanted]
                    for c in new:
                        sid = len(subs) + 1
                        subs[sid] = c["topic"]
                        received.setdefault("schemas", {})[c["topic"]] = c["schemaName"]
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": sid, "channelId": c["id"]} for sid, c in
                            zip([s for s, t in subs.items() if t in {c["topic"] for c in new}], new)]}))
            else:
                assert msg[0] == 0x01  # MessageData
                sid, t_ns = struct.unpack_from("<IQ", msg, 1)
                topic = subs[sid]
                received.setdefault("counts", {}).setdefault(topic, 0)
                received["counts"][topic] += 1
                if topic == "/vision/detection":
                    received.setdefault("detections", []).append(json.loads(msg[13:]))
                if topic == "/camera/image":
                    received["last_image_bytes"] = len(msg) - 13


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("fox") / "flight"
    scenario = resolve("paper-1")[0]
    received: dict = {}
    port = _free_port()

    async def go():
        stop = asyncio.Event()
        client = asyncio.ensure_future(_live_client(port, received, stop))
        try:
            summary = await fly_scenario(scenario, out, MissionConfig(), video=False, live_port=port)
        finally:
            await asyncio.sleep(0.3)
            stop.set()
            await client
        return summary

    summary = asyncio.run(go())
    return summary, out, received


def test_the_flight_is_logged_as_mcap_with_foxglove_schemas(flight):
    summary, out, _ = flight
    assert summary["success"], summary["reason"]
    topics = mcap_summary(out / "flight.mcap")
    assert {t: v["schema"] for t, v in topics.items()} == SCHEMAS
    rows = read_log(out / "log.jsonl")
    framed = [r for r in rows if r.get("frame_seq") is not None]
    n = {t: v["messages"] for t, v in topics.items()}
    assert n["/tick"] == n["/control/errors"] == n["/control/command"] == len(rows) > 100
    assert n["/vehicle/telemetry"] == n["/vehicle/pose"] == n["/tf"] == len(rows)
    assert n["/camera/image"] == n["/vision/annotations"] == n["/camera/calibration"] == len(framed)
    assert n["/vision/detection"] == sum(1 for r in rows if r.get("obs")) > 100
    phases = [p for i, p in enumerate(r["phase"] for r in rows) if i == 0 or p != rows[i - 1]["phase"]]
    assert n["/mission/phase"] == len(phases) >= 7
    assert topics["/camera/image"]["encoding"] == "protobuf" and topics["/tick"]["encoding"] == "json"


def test_replay_of_the_mcap_reproduces_the_flights_detections(flight, tmp_path):
    from companion.flightlog import FlightRecorder

    summary, out, _ = flight
    source = open_source(out)
    assert source.kind == "mcap" and source.camera.size == (480, 360)
    with FlightRecorder(tmp_path / "replay", source.camera, video=True) as rec:
        result = replay(source, MissionConfig(), recorder=rec)
    recorded = sum(1 for r in read_log(out / "log.jsonl") if r.get("obs"))
    assert result["compared"] == recorded and result["only_in_flight"] == 0 and result["only_in_replay"] == 0
    # the recorded frames are JPEG-compressed: the answers move by a fraction of a pixel (a homography's by
    # 0.2-0.5 px), never by more than a pixel, and nearly all by less than half a pixel
    assert result["center_diff_px_median"] < 0.05 and result["within_0_5_px"] >= 0.99, result
    assert result["center_diff_px_max"] < 1.0, result
    assert result["reference_captured"]
    rows = read_log(tmp_path / "replay" / "log.jsonl")
    assert sum(1 for r in rows if r.get("cmd")) > 100
    assert (tmp_path / "replay" / "plots.png").stat().st_size > 10_000
    assert (tmp_path / "replay" / "video.mp4").stat().st_size > 10_000


def test_a_websocket_client_receives_frames_and_detections_live(flight):
    _, _, received = flight
    assert "serverInfo" in received["ops"] and "advertise" in received["ops"]
    assert received["schemas"]["/camera/image"] == "foxglove.CompressedImage"
    counts = received["counts"]
    assert counts["/camera/image"] > 20 and counts["/vision/annotations"] > 20, counts
    assert counts["/vision/detection"] > 20, counts
    assert received["last_image_bytes"] > 5_000
    det = received["detections"][-1]
    assert len(det["center_px"]) == 2 and len(det["corners_px"]) == 4 and det["depth_m"] > 0


def test_a_reference_cut_from_the_recording_flies_another_start(flight, tmp_path, capsys):
    """`companion reference FLIGHT_DIR` takes an exit frame of the recording; `sim --reference` flies with it."""
    import argparse

    from companion.commands import reference as ref_cmd
    from companion.commands import sim as sim_cmd

    _, out, _ = flight
    for mod, argv in ((ref_cmd, [str(out), "--out", str(tmp_path / "ref"), "--json"]),
                      (sim_cmd, ["--scenario", "paper-2", "--reference", str(tmp_path / "ref"), "--no-video",
                                 "--no-mcap", "--json", "--out", str(tmp_path / "f2")])):
        p = argparse.ArgumentParser()
        mod.add_arguments(p)
        code = mod.run(p.parse_args(argv))
        result = json.loads(capsys.readouterr().out)
        assert code == 0, result
    assert result["success"] and not result["reference_captured"]  # flown on the given reference
    assert result["phase_durations_s"]["ALIGN_EXIT"] > 0
    assert not (tmp_path / "f2" / "flight.mcap").exists()
