"""``companion replay FLIGHT_DIR | FILE.mcap | VIDEO``: the vision and the controller over recorded frames.

    companion replay SOURCE [--out DIR] [--config FILE.toml] [--reference DIR] [--mode entrance|exit]
                     [--no-video] [--json]

Open loop (see :mod:`companion.replay`): every recorded frame goes through this code's vision, in the
phase the flight was in (``--mode`` for plain videos, which have no phases), and the controller computes
the command it would have sent.  The replay's folder (default ``SOURCE/replay`` for a flight folder,
else ``replay-<name>`` beside the source) gets ``log.jsonl``, ``plots.png`` and the annotated
``video.mp4``.  A progress bar runs on stderr; the summary says how many frames were seen and, for a
recorded flight, how far the replayed detections are from the flight's own (``center_diff_px_*``).
``--json`` prints the summary as one object.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", type=Path, metavar="SOURCE", help="a flight folder, a flight.mcap file or a video file")
    p.add_argument("--out", type=Path, default=None, help="folder for the replay's log, plots and video")
    p.add_argument("--config", type=Path, default=None, help="mission config TOML (camera, thresholds, gains ...)")
    p.add_argument("--reference", type=Path, default=None, metavar="DIR",
                   help="Part 2 reference folder made by `companion reference` (default: captured as in flight)")
    p.add_argument("--mode", choices=("entrance", "exit"), default="entrance",
                   help="vision for frames without a recorded phase (plain videos): entrance (Part 1) or exit (Part 2)")
    p.add_argument("--no-video", action="store_true", help="do not write the annotated video")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def default_out(source: Path) -> Path:
    if source.is_dir():
        return source / "replay"
    return source.parent / f"replay-{source.stem}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from companion.config import MissionConfig, load_config
    from companion.flightlog import FlightRecorder
    from companion.replay import open_source, replay

    config = load_config(args.config) if args.config else MissionConfig()
    source = open_source(args.source)
    reference = None
    if args.reference is not None:
        from companion.reference import load_reference

        reference = load_reference(args.reference)
    camera = source.camera or config.camera
    out = args.out or default_out(args.source)
    bar = tqdm(total=source.count, unit="tick", desc="replay", file=sys.stderr, disable=args.json or None,
               leave=False)
    with FlightRecorder(out, camera, video=not args.no_video) as rec:
        summary = replay(source, config, reference=reference, mode=args.mode, recorder=rec,
                         on_tick=lambda row: bar.update(1))
    bar.close()
    summary["out"] = str(out)
    (out / "replay.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"replayed {summary['frames']} frames of {summary['source']} ({summary['kind']}): "
          f"{summary['detections']} detections")
    if summary["compared"] or summary["only_in_flight"] or summary["only_in_replay"]:
        print(f"  against the flight: {summary['compared']} detections in both, {summary['only_in_flight']} only in "
              f"the flight, {summary['only_in_replay']} only in the replay")
    if summary["center_diff_px_median"] is not None:
        print(f"  centre difference median {summary['center_diff_px_median']:.3f} px, max "
              f"{summary['center_diff_px_max']:.3f} px, {summary['within_0_5_px'] * 100:.1f} % within 0.5 px")
    print(f"  log, plots and video: {out}")
    return 0
