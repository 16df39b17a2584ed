"""``companion sim``: the whole passage flight in the embedded SITL world (the main job).

    companion sim [--scenario NAME|FILE.toml] [--trials N] [--seed S] [--json] [--out DIR]
                  [--config FILE.toml] [--jobs J | --ray [ADDRESS]] [--no-video] [--realtime]
                  [--reference DIR] [--no-mcap] [--live [PORT]] [--live-host HOST]

One flight prints progress (phase changes) to stderr and a summary; ``--json`` prints one JSON object
with ``success``, ``phase``, ``collisions``, ``min_clearance_m``, ``duration_s`` and ``out`` (and more).
Several flights (``--scenario paper``, ``--trials``) print one object with ``trials``, ``success_rate``
and ``flights``, and writes ``report.json`` and ``report.png`` (success by condition, failure reasons,
time per phase) beside ``summary.json``; ``--ray`` flies them on a local Ray, ``--ray ADDRESS`` on a
cluster (``ray`` is an optional extra).  A flight succeeds when the mission says so, the vehicle truly went in and back out,
and it touched nothing.  Each flight's folder also gets ``flight.mcap`` (open it in Foxglove) when
foxglove-sdk is installed; ``--live`` serves the flight as it happens to Foxglove over WebSocket.

SIGINT (Ctrl-C) and SIGTERM hold and land the vehicle, write the flight's record and exit with 130 / 143
(:mod:`companion.signals`); a sweep passes the signal on to its worker processes and stops.  A flight that
fails with an error is reported as a failed flight and the sweep goes on.  Arguments are checked before
any world is built.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper-1",
                   help="paper-1 .. paper-6, paper (all six), random, hard, dark (hard in a dark room), rig (hard "
                        "on another rig: camera, mount, airframe, entrance), default, or a scenario TOML file "
                        "(default: paper-1)")
    p.add_argument("--trials", type=int, default=1, help="number of flights (random scenarios: N draws)")
    p.add_argument("--seed", type=int, default=0, help="seed for --scenario random / repeated trials")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for the flight log, plots and video (default: flights/<time>-<scenario>)")
    p.add_argument("--config", type=Path, default=None, help="mission config TOML (thresholds, gains, ...)")
    p.add_argument("--jobs", type=int, default=1, help="flights flown in parallel processes (default 1)")
    p.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS",
                   help="fly the trials on Ray: a local one, or the cluster at ADDRESS (pip install ray)")
    p.add_argument("--no-video", action="store_true", help="do not write the annotated video")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to the wall clock")
    add_flight_options(p)


def add_flight_options(p: argparse.ArgumentParser) -> None:
    """``--reference``, ``--no-mcap``, ``--live [PORT]`` and ``--live-host`` (shared with ``companion fly``)."""
    p.add_argument("--reference", type=Path, default=None, metavar="DIR",
                   help="Part 2 reference made by `companion reference` (default: captured in flight)")
    p.add_argument("--no-mcap", action="store_true",
                   help="do not write flight.mcap (written by default when foxglove-sdk is installed)")
    p.add_argument("--live", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                   help="serve a live view over the Foxglove WebSocket protocol (default port 8765)")
    p.add_argument("--live-host", default=None,
                   help="address the live view binds to (default 127.0.0.1: this machine only; 0.0.0.0: all)")


def flight_options(args: argparse.Namespace, output=None) -> dict[str, Any]:
    """The :func:`companion.mission.fly` keywords that :func:`add_flight_options` gave, over the config's
    ``[output]`` (a :class:`companion.settings.OutputSettings`)."""
    from companion.errors import ConfigError
    from companion.settings import OutputSettings

    output = output or OutputSettings()
    if args.live is None and output.live:
        args.live = output.live_port
    args.live_host = args.live_host or output.live_host
    if args.live is not None and not 0 <= args.live <= 65535:
        raise ConfigError(f"--live PORT must be 0..65535, got {args.live}")
    opts: dict[str, Any] = {"mcap": False if args.no_mcap or not output.mcap else None}
    if args.reference is not None:
        from companion.reference import load_reference

        opts["reference"] = load_reference(args.reference)
    if args.live is not None:
        opts.update(live_port=args.live, live_host=args.live_host)
    return opts


def check_arguments(args: argparse.Namespace) -> None:
    """Refuse impossible arguments before anything heavy starts (one line each, naming the flag)."""
    from companion.errors import ConfigError

    if args.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
    if args.trials < 1:
        raise ConfigError(f"--trials must be >= 1, got {args.trials}")
    if not 0 <= args.seed < 2**63:
        raise ConfigError(f"--seed must be a whole number in 0 .. 2**63-1, got {args.seed}")


def prepare_out(path: Path, flag: str = "--out") -> Path:
    """Create the flight folder now, so that a bad ``--out`` fails before the world is built."""
    from companion.errors import ConfigError

    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except FileExistsError:
        raise ConfigError(f"{flag} {path}: a file of that name is in the way; give a folder path") from None
    except NotADirectoryError:
        raise ConfigError(f"{flag} {path}: a part of the path is a file, not a folder; give a folder path") from None
    except OSError as exc:
        raise ConfigError(f"{flag} {path}: cannot create or write the folder ({exc.strerror}); "
                          f"give a writable folder") from None
    return path


def run(args: argparse.Namespace) -> int:
    from companion import signals
    from companion.errors import ConfigError
    from companion.settings import load_settings
    from sitl.scenarios import resolve

    check_arguments(args)
    settings = load_settings(args.config)  # one file: mission tables, [vehicle], [output]
    config = settings.mission
    options = flight_options(args, settings.output)
    scenarios = resolve(args.scenario, trials=args.trials, seed=args.seed)
    single = len(scenarios) == 1
    if "live_port" in options and not single:
        raise ConfigError("--live serves one flight: fly a single scenario with it (no --trials, not 'paper')")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = prepare_out(args.out or Path("flights") / f"{stamp}-{Path(args.scenario).stem}")
    outs = [base if single else base / f"{i:03d}-{s.name.replace('#', '-')}" for i, s in enumerate(scenarios)]
    video = not args.no_video and settings.output.video
    progress = None if args.json or not single else _progress_printer()
    jobs = [(s, o, config, video, args.realtime, options) for s, o in zip(scenarios, outs)]
    flights: list[dict[str, Any]] = []
    if "live_port" in options and not args.json:
        print(f"live view: ws://{args.live_host}:{args.live} (Foxglove: Open connection > Foxglove WebSocket)",
              file=sys.stderr, flush=True)
    from tqdm import tqdm

    from companion.commands.sweep import conditions, fly_on_ray

    # sweeps: a progress bar on stderr (terminals only) under the per-flight lines
    bar = tqdm(total=len(jobs), unit="flight", desc="sweep", file=sys.stderr, leave=False,
               disable=True if args.json or single else None)

    def done(i: int) -> None:
        if not single:
            flights[-1]["conditions"] = conditions(scenarios[i])
        bar.update(1)
        if not args.json and not single:
            bar.clear()
            _print_flight_line(i, len(jobs), flights[-1])
            bar.refresh()

    pool = not single and args.jobs > 1 and args.ray is None
    if not single and args.ray is not None:
        main = fly_on_ray(_fly_in_process, jobs, args.ray, flights, done)
    elif pool:
        main = _fly_pool(jobs, args.jobs, flights, done)
    else:
        main = _fly_each(jobs, flights, progress, done)
    runner = "ray" if not single and args.ray is not None else f"pool x{args.jobs}" if pool else "in process"
    t0 = time.perf_counter()
    try:
        signals.run(main, forward_to_workers=pool)
    except BaseException:
        if not single and flights:  # a stopped sweep still reports the flights it finished
            _write_report(flights, base, runner, time.perf_counter() - t0, interrupted=True)
        raise
    finally:
        bar.close()
    report: dict[str, Any] = flights[0] if single else _write_report(flights, base, runner, time.perf_counter() - t0)
    if args.json:
        print(json.dumps(report))
    else:
        _print_summary(report, single)
    return 0 if (report["success"] if single else report["success_rate"] == 1.0) else 1


def _write_report(flights: list[dict[str, Any]], base: Path, runner: str, wall_s: float,
                  interrupted: bool = False) -> dict[str, Any]:
    from companion.commands.sweep import write_report
    from companion.flightlog import write_summary

    ok = [f for f in flights if f["success"]]
    report = {
        "trials": len(flights),
        "success_rate": round(len(ok) / len(flights), 4),
        "collisions": sum(f.get("collisions", 0) for f in flights),
        "collisions_in_successful": sum(f.get("collisions", 0) for f in ok),
        "median_duration_s": round(statistics.median(f.get("duration_s", 0.0) for f in flights), 3),
        "min_clearance_m": round(min(f.get("min_clearance_m", 0.0) for f in flights), 4),
        "runner": runner,
        "wall_s": round(wall_s, 1),
        "out": str(base),
        "flights": flights,
    }
    if interrupted:
        report["interrupted"] = True
    write_summary(base, report)
    write_report(report, base)
    return report


async def _fly_each(jobs: list[tuple], flights: list[dict[str, Any]], progress, done) -> None:
    for i, job in enumerate(jobs):
        flights.append(await _fly_reported(job, on_tick=progress))
        done(i)


async def _fly_pool(jobs: list[tuple], workers: int, flights: list[dict[str, Any]], done) -> None:
    import concurrent.futures
    import functools

    from companion.errors import Interrupted

    loop = asyncio.get_running_loop()
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers)
    try:
        futures = [loop.run_in_executor(pool, _fly_in_process, job) for job in jobs]
        for i, fut in enumerate(futures):
            flight = await fut
            if "interrupted" in flight:  # the worker was signalled: it landed; stop the sweep
                raise Interrupted(flight["interrupted"], flight["signal_number"])
            flights.append(flight)
            done(i)
    finally:  # flights under way land and finish their records; the ones not started are dropped
        await loop.run_in_executor(None, functools.partial(pool.shutdown, wait=True, cancel_futures=True))


async def _fly_reported(job: tuple, on_tick=None) -> dict[str, Any]:
    """One flight of a sweep: its summary, or a failed flight's line if it ended in an error."""
    from companion.errors import Interrupted

    scenario, out = job[0], job[1]
    try:
        return await fly_scenario(*job[:5], on_tick=on_tick, **job[5])
    except (Interrupted, asyncio.CancelledError):
        raise
    except Exception as exc:  # report the bad flight and go on with the others
        log.error("flight %s failed: %s: %s", scenario.name, type(exc).__name__, exc,
                  exc_info=logging.getLogger().isEnabledFor(logging.DEBUG))
        return {"scenario": scenario.name, "success": False, "phase": None, "ended": "crashed",
                "reason": f"{type(exc).__name__}: {exc}", "duration_s": 0.0, "collisions": 0,
                "min_clearance_m": 0.0, "out": str(out)}


def score(summary: dict[str, Any], vehicle) -> dict[str, Any]:
    """The mission's summary with what the vehicle's ground truth says, where it has one (the simulator).

    Success then needs the mission's word, a real pass through and no contact; ``landed`` and
    ``final_height_m`` say where the vehicle ended, ``entry_offset_m`` and ``exit_offset_m`` where it
    crossed the entrance plane (right, down of the entrance centre, m; null if it did not).  A vehicle
    without truth reports the mission's word and ``collisions: null`` (nothing here can see).
    """
    out = dict(summary)
    scenario = getattr(vehicle, "scenario", None)
    truth = getattr(vehicle, "truth", None)
    out.update(scenario=scenario.name if scenario is not None else None, vehicle=vehicle.name)
    stats = getattr(vehicle, "stats", None)
    if callable(stats):  # link counters of real backends (lost replies, malformed state, video errors)
        out["vehicle_stats"] = stats()
    if truth is None:
        out.update(collisions=None, collision_surfaces=None, min_clearance_m=None, passed_through=None)
        return out
    reason = summary.get("reason")
    if summary.get("success") and truth.collided:
        reason = f"collided with {truth.collisions[0].surface} at t={truth.collisions[0].time_s:.2f} s"
    elif summary.get("success") and not truth.passed_through:
        reason = "the mission believed it passed, but the vehicle did not go in and back out"
    out.update(
        success=bool(summary.get("success")) and truth.passed_through and not truth.collided,
        reason=reason,
        collisions=len(truth.collisions),
        collision_surfaces=sorted({c.surface for c in truth.collisions}),
        min_clearance_m=round(float(truth.min_clearance_m), 4),
        passed_through=truth.passed_through,
        entry_offset_m=_offset(truth.entry_offset_m),
        exit_offset_m=_offset(truth.exit_offset_m),
    )
    if hasattr(vehicle, "true_pose"):
        out.update(landed=not vehicle.flying,
                   final_height_m=round(-float(vehicle.true_pose().position_ned_m[2]), 3))
    return out


def _offset(yz: tuple[float, float] | None) -> list[float] | None:
    return None if yz is None else [round(float(v), 4) for v in yz]


async def fly_scenario(scenario, out: Path, config, video: bool = True, realtime: bool = False,
                       on_tick=None, **fly_options: Any) -> dict[str, Any]:
    """Fly one scenario on a fresh :class:`vehicles.sim.SimVehicle`; the flight's JSON summary.

    ``fly_options`` go to :func:`companion.mission.fly` (``reference``, ``mcap``, ``live_port`` ...).
    """
    from vehicles.base import VehicleError
    from vehicles.sim import SimVehicle

    summary: dict[str, Any] | None = None
    try:
        async with SimVehicle(scenario, realtime=realtime) as vehicle:
            summary = await fly_vehicle(vehicle, config, out, video=video, on_tick=on_tick, **fly_options)
    except VehicleError as exc:
        if summary is None:
            raise
        # the flight ended and was scored; landing once more on the way out failed (a vehicle pinned
        # against the box's wall does not touch down): keep the flight's summary, say so in it
        log.warning("%s: the vehicle was still flying after the flight and did not land: %s", scenario.name, exc)
        summary["after_flight"] = f"{type(exc).__name__}: {exc}"
        if summary.get("out"):
            from companion.flightlog import write_summary

            write_summary(summary["out"], summary)
    return summary


def scenario_config(config, scenario):
    """The mission config flown in ``scenario``: its own camera, entrance, box and airframe."""
    return replace(config, camera=scenario.camera.model, window=scenario.window, box=scenario.box.shape,
                   airframe=scenario.vehicle.airframe)


async def fly_vehicle(vehicle, config, out: Path, video: bool = True, on_tick=None,
                     **fly_options: Any) -> dict[str, Any]:
    """Fly the mission on a connected ``vehicle``; the flight's JSON summary (also in ``out/summary.json``).

    A simulated vehicle (one with a ``scenario`` and a ``truth``) flies with the scenario's geometry and
    is scored on the ground truth (:func:`score`).  ``summary.json`` is written by the mission's recorder
    on every end, also when the flight is cancelled or crashes, with the same scoring.
    """
    from companion.mission import fly

    scenario = getattr(vehicle, "scenario", None)
    if scenario is not None:
        config = scenario_config(config, scenario)
    result = await fly(vehicle, config, out_dir=out, video=video, on_tick=on_tick,
                       summarize=lambda summary: score(summary, vehicle), **fly_options)
    return score(result.to_json(), vehicle)


def _fly_in_process(job: tuple) -> dict[str, Any]:
    import cv2

    from companion import signals
    from companion.errors import Interrupted

    cv2.setNumThreads(1)
    try:
        return signals.run(_fly_reported(job))
    except Interrupted as exc:  # (its own __init__ does not pickle: tell the parent in plain data)
        return {"interrupted": exc.signal_name, "signal_number": exc.signal_number}


def _progress_printer():
    last = {"phase": None}

    def on_tick(row: dict[str, Any]) -> None:
        if row["phase"] != last["phase"]:
            last["phase"] = row["phase"]
            extra = f"  D={row['depth_m']:.2f} m" if row.get("depth_m") is not None else ""
            print(f"  t={row['t_s']:6.2f} s  {row['phase']}{extra}", file=sys.stderr, flush=True)

    return on_tick


def _print_flight_line(i: int, n: int, f: dict[str, Any]) -> None:
    status = "ok  " if f["success"] else "FAIL"
    print(f"[{i + 1:3d}/{n}] {status} {f['scenario']:<14} {f['duration_s']:6.1f} s  phase {str(f['phase']):<10} "
          f"collisions {f['collisions']}  min clearance {f['min_clearance_m'] * 100:5.1f} cm"
          + ("" if f["success"] else f"  ({f['reason']})"), flush=True)


#: What a flight folder may hold, in the order the summary names it.
_OUTPUTS = (("log.jsonl", "log"), ("plots.png", "plots"), ("video.mp4", "video"), ("flight.mcap", "MCAP"))


def _written(out: str) -> str:
    """'log, plots and video' (whatever the flight folder really holds)."""
    names = [label for name, label in _OUTPUTS if (Path(out) / name).is_file()] or ["summary"]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _print_summary(report: dict[str, Any], single: bool) -> None:
    if single:
        f = report
        where = f.get("scenario") or f.get("vehicle")
        if f.get("collisions") is None:
            contact = "collisions unknown (no ground truth)"
        else:
            contact = f"{f['collisions']} collisions, min clearance {f['min_clearance_m'] * 100:.1f} cm"
        print(f"{'SUCCESS' if f['success'] else 'FAILED'}: {where} in {f['duration_s']:.1f} s, "
              f"last phase {f['phase']}, {contact}")
        if not f["success"]:
            print(f"  reason: {f['reason']}")
        times = ", ".join(f"{k} {v:.1f}s" for k, v in f["phase_durations_s"].items())
        print(f"  phases: {times}")
        if f.get("latency_ms_p99") is not None:
            print(f"  frame-to-command latency p50 {f['latency_ms_p50']:.1f} ms, p99 {f['latency_ms_p99']:.1f} ms")
        print(f"  {_written(f['out'])}: {f['out']}")
    else:
        print(f"{report['trials']} flights: success rate {report['success_rate']:.2f}, "
              f"{report['collisions']} collisions, median duration {report['median_duration_s']:.1f} s, "
              f"min clearance {report['min_clearance_m'] * 100:.1f} cm; summary in {report['out']}")
