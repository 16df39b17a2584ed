"""``python -m sitl.mavlink``: the scripted PX4/ArduPilot autopilot on loopback, flying the SITL world.

Prints one JSON line when it is ready (``{"ready": true, "port": ...}``) and, on SIGINT/SIGTERM or after
``--duration``, one JSON summary (truth: collisions, clearance; setpoint rate and jitter; events).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys

from sitl.faults import FaultSpec
from sitl.mavlink import FLAVOURS, AutopilotServer, Faults, load_key


def _hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"{text!r} is not HOST:PORT")
    return host or "127.0.0.1", int(port)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sitl.mavlink", description=__doc__.splitlines()[0])
    p.add_argument("--autopilot", choices=sorted(FLAVOURS), default="px4")
    p.add_argument("--scenario", default="paper-1", help="scenario name or TOML file (one scenario)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target", type=_hostport, help="send to HOST:PORT, where MAVSDK listens "
                                                    "(udpin://0.0.0.0:PORT); default 127.0.0.1:14540")
    g.add_argument("--listen", type=_hostport, help="listen on HOST:PORT (MAVSDK udpout://HOST:PORT)")
    p.add_argument("--signing-key", help="require MAVLink 2 signing: key file (32 bytes) or 64 hex digits")
    p.add_argument("--loss", type=float, default=0.0, help="drop this share of frames each way (0..1)")
    p.add_argument("--delay", type=float, default=0.0, help="delay outgoing frames by this many seconds")
    p.add_argument("--fault", action="append", default=[], metavar="DIR=SPEC",
                   help="faults one way, DIR out or in, SPEC as sitl.faults.FaultSpec.parse "
                        "(e.g. out=loss=0.2,jitter_s=0.05,reorder=0.1); overrides --loss/--delay that way")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument("--prearm", type=float, default=0.0, metavar="S",
                   help="deny arming for the first S seconds (pre-arm checks failing, as while a real EKF settles)")
    p.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: run until killed)")
    p.add_argument("-v", "--verbose", action="count", default=0)
    return p


def _faults(args: argparse.Namespace) -> Faults:
    ways = {"out": FaultSpec(loss=args.loss, delay_s=args.delay), "in": FaultSpec(loss=args.loss)}
    for item in args.fault:
        way, sep, spec = item.partition("=")
        if not sep or way not in ways:
            raise SystemExit(f"--fault {item!r}: write out=KEY=VALUE,... or in=KEY=VALUE,...")
        ways[way] = FaultSpec.parse(spec)
    return Faults(outgoing=ways["out"], incoming=ways["in"], seed=args.seed)


async def _main(args: argparse.Namespace) -> int:
    target = args.target if args.target or args.listen else ("127.0.0.1", 14540)
    server = AutopilotServer(args.autopilot, args.scenario, target=target, listen=args.listen,
                             signing_key=load_key(args.signing_key) if args.signing_key else None,
                             faults=_faults(args), prearm_s=args.prearm)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await server.start()
    print(json.dumps({"ready": True, "autopilot": args.autopilot, "scenario": server.scenario.name,
                      "port": server.link.local_port, "target": target and f"{target[0]}:{target[1]}",
                      "listen": args.listen and f"{args.listen[0]}:{args.listen[1]}"}), flush=True)
    try:
        if args.duration > 0:
            await asyncio.wait_for(stop.wait(), args.duration)
        else:
            await stop.wait()
    except asyncio.TimeoutError:
        pass
    summary = server.autopilot.summary()
    await server.stop()
    print(json.dumps(summary), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return asyncio.run(_main(args))
    except ValueError as exc:
        print(f"sitl.mavlink: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
