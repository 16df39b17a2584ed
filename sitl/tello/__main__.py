"""``python -m sitl.tello``: the Tello emulator on loopback (see :mod:`sitl.tello.emulator`).

Prints ``tello emulator listening on HOST:PORT`` when ready; on SIGINT/SIGTERM prints the ground truth as
one JSON line (and writes it to ``--truth FILE``) and exits.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys
from pathlib import Path
from typing import Any

from sitl.faults import FaultSpec
from sitl.tello.emulator import TelloEmulator


def _parse_faults(items: list[str]) -> dict[str, FaultSpec]:
    out: dict[str, FaultSpec] = {}
    for item in items:
        port, sep, spec = item.partition("=")
        if not sep or port not in ("command", "command_in", "state", "video"):
            raise SystemExit(f"--fault {item!r}: write PORT=KEY=VALUE,... with PORT command, command_in, state or video")
        out[port] = FaultSpec.parse(spec)
    return out


async def _serve(args: argparse.Namespace) -> dict[str, Any]:
    emu = TelloEmulator(args.scenario, host=args.host, port=args.port, state_port=args.state_port,
                        video_port=args.video_port, sdk=args.sdk, faults=_parse_faults(args.fault),
                        seed=args.seed, video=not args.no_video)
    await emu.start()
    print(f"tello emulator listening on {args.host}:{emu.bound_port}", flush=True)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await stop.wait()
    truth = emu.truth()
    await emu.stop()
    return truth


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sitl.tello", description="A DJI Tello on loopback, flying the SITL world.")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8889, help="command port (default 8889; 0: any free port)")
    p.add_argument("--state-port", type=int, default=8890, help="client port state goes to (default 8890)")
    p.add_argument("--video-port", type=int, default=11111, help="client port video goes to (default 11111)")
    p.add_argument("--scenario", default="paper-1", help="SITL scenario name or TOML file (default paper-1)")
    p.add_argument("--sdk", choices=("1.3", "2.0"), default="2.0", help="firmware SDK the state format follows")
    p.add_argument("--fault", action="append", default=[], metavar="PORT=SPEC",
                   help="e.g. command=loss=0.3,reorder=0.2 (ports: command, command_in, state, video)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument("--no-video", action="store_true", help="no camera (faster; streamon answers error)")
    p.add_argument("--truth", type=Path, default=None, help="write the ground truth JSON here at exit")
    p.add_argument("-v", "--verbose", action="count", default=0)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    truth = asyncio.run(_serve(args))
    text = json.dumps(truth)
    if args.truth is not None:
        args.truth.write_text(text + "\n")
    print(text, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
