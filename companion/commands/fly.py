"""``companion fly``: the passage mission on a real or emulated vehicle named by a URL.

    companion fly --vehicle URL [--camera SOURCE] [--json] [--out DIR] [--config FILE.toml] [--no-video]
                  [--reference DIR] [--no-mcap] [--live [PORT]] [--live-host HOST]

URL: ``sim[:SCENARIO]``, ``tello[://HOST[:PORT]]`` or any scheme of :data:`vehicles.urls.SCHEMES`.
The same mission, progress, outputs and JSON summary as ``companion sim`` (the code is shared with it);
on a vehicle without ground truth ``collisions`` and ``min_clearance_m`` are null.  SIGINT and SIGTERM
hold and land the vehicle and exit with 130 / 143 (:mod:`companion.signals`, shared with ``companion sim``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default=None,
                   help="vehicle URL: sim[:SCENARIO], tello[://HOST[:PORT]] (a Tello on its Wi-Fi: 'tello'), ... "
                        "(default: the config's [vehicle] url, else sim)")
    p.add_argument("--camera", default=None,
                   help="camera SOURCE for vehicles without a camera of their own (MAVLink)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for the flight log, plots and video (default: flights/<time>-<vehicle>)")
    p.add_argument("--config", type=Path, default=None, help="mission config TOML (camera, window, gains ...)")
    p.add_argument("--no-video", action="store_true", help="do not write the annotated video")
    from companion.commands.sim import add_flight_options

    add_flight_options(p)


def run(args: argparse.Namespace) -> int:
    import sys

    from companion import signals
    from companion.commands.sim import _print_summary, _progress_printer, flight_options, prepare_out
    from companion.settings import load_settings
    from vehicles.urls import open_vehicle, split_url

    settings = load_settings(args.config)  # one file: mission tables, [vehicle], [output]
    config = settings.mission
    args.vehicle = args.vehicle or settings.vehicle.url
    args.camera = args.camera or settings.vehicle.camera or None
    vehicle = open_vehicle(args.vehicle, camera=args.camera, config=config)
    scheme = split_url(args.vehicle)[0]
    out = prepare_out(args.out or Path("flights") / f"{time.strftime('%Y%m%d-%H%M%S')}-{scheme}")
    progress = None if args.json else _progress_printer()
    options = flight_options(args, settings.output)
    if "live_port" in options and not args.json:
        print(f"live view: ws://{args.live_host}:{args.live} (Foxglove: Open connection > Foxglove WebSocket)",
              file=sys.stderr, flush=True)
    video = not args.no_video and settings.output.video
    report = signals.run(_fly(vehicle, config, out, video, progress, options))
    if args.json:
        print(json.dumps(report))
    else:
        _print_summary(report, single=True)
    return 0 if report["success"] else 1


async def _fly(vehicle, config, out: Path, video: bool, progress, options: dict[str, Any]) -> dict[str, Any]:
    from companion.commands.sim import fly_vehicle

    async with vehicle:
        return await fly_vehicle(vehicle, config, out, video=video, on_tick=progress, **options)
