"""Sweeps for ``companion sim --trials N``: where the flights run (local process pool, or Ray) and the report.

* :func:`fly_on_ray`: every job flown once as a Ray task, results in job order (``companion sim --ray``;
  the local process pool is :mod:`companion.commands.sim`'s default).  ``address=""`` starts a local Ray,
  ``"HOST:PORT"`` (or ``ray://...``) joins a cluster whose nodes have this package installed.  A flight is
  a pure function of its scenario (lockstep simulation), so both give the same results.
* :func:`conditions`: the conditions a flight was flown in (camera rate and latency, gusts, light,
  start), for the report.
* :func:`write_report`: ``report.json`` and ``report.png`` beside the sweep's ``summary.json``: success by
  condition (binned), failure reasons, time per phase, how the flights left the box.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import math
import statistics
from pathlib import Path
from typing import Any, Callable, Sequence

log = logging.getLogger(__name__)

#: Bin edges per condition (the last bin is open-ended).
BINS: dict[str, tuple[float, ...]] = {
    "fps": (0, 8, 12, 20, 31),
    "latency_ms": (0, 100, 150, 200, 260),
    "gust_m_s": (0, 0.05, 0.1, 0.2, 0.4),
    "light": (0, 0.8, 1.0, 1.2, 3.0),
    "interior": (0, 0.4, 0.5, 0.6, 1.0),
    "room": (0, 0.1, 0.2, 0.3, 0.5),
    "start_distance_m": (0, 2.0, 2.5, 3.0, 4.0),
    "start_side_m": (0, 0.5, 1.0, 1.5, 2.5),
}


def conditions(scenario) -> dict[str, float]:
    """What a flight was flown in, from its scenario."""
    from sitl.layout import WorldLayout

    b = scenario.box
    bx, by, _ = WorldLayout(scenario).box_xyz(*scenario.start.position_ned_m)  # the start in the box frame
    along, across = -bx, by
    return {
        "fps": scenario.camera.fps,
        "latency_ms": round(1000.0 * scenario.camera.latency_s, 1),
        "gust_m_s": scenario.wind.gust_std_m_s,
        "light": scenario.lighting.brightness,
        "interior": scenario.lighting.box_interior,
        "room": scenario.lighting.room_albedo,
        "start_distance_m": round(along, 3),
        "start_side_m": round(abs(across), 3),
        "box_yaw_deg": round(math.degrees(b.yaw_rad), 1),
        "entrance_height_m": b.entrance_height_m,
        # the rig: camera, mount, airframe and entrance (the ``rig`` family varies them)
        "fx_px": scenario.camera.model.fx,
        "tilt_deg": round(math.degrees(scenario.camera.tilt_rad), 1),
        "velocity_tau_s": scenario.vehicle.velocity_time_constant_s,
        "entrance_width_m": scenario.window.width_m,
    }


async def fly_on_ray(fly: Callable[[tuple], dict[str, Any]], jobs: Sequence[tuple], address: str,
                     flights: list[dict[str, Any]], done: Callable[[int], None]) -> None:
    """Fly every job with ``fly`` (a picklable top-level function) as a Ray task, appending the results to
    ``flights`` in job order and calling ``done(i)`` after each.  ``address=""`` starts a local Ray (and
    shuts it down after), ``"HOST:PORT"`` / ``"ray://..."`` joins a cluster whose nodes have this package.
    Cancelled (a signal), it cancels the tasks not finished; a task that reports it was signalled stops the
    sweep as the process pool does.
    """
    from companion.errors import ConfigError, Interrupted

    try:
        import ray
    except ImportError:
        raise ConfigError("--ray needs Ray: pip install 'narrow-passage-companion[ray]' (or pip install ray)") from None
    loop = asyncio.get_running_loop()
    started = not ray.is_initialized()
    if started:  # on this (the main) thread: Ray installs its signal handlers here
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.WARNING)
    refs: list[Any] = []
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(fly)
        refs = [remote.remote(job) for job in jobs]
        for i, ref in enumerate(refs):
            flight = await loop.run_in_executor(None, ray.get, ref)
            if "interrupted" in flight:
                raise Interrupted(flight["interrupted"], flight["signal_number"])
            flights.append(flight)
            done(i)
    finally:
        for ref in refs[len(flights):]:
            ray.cancel(ref)
        if started:
            ray.shutdown()


def _bin_label(edges: tuple[float, ...], v: float) -> str:
    for lo, hi in zip(edges, edges[1:]):
        if lo <= v < hi:
            return f"{lo:g}-{hi:g}"
    return f">={edges[-1]:g}"


def summarise(flights: list[dict[str, Any]]) -> dict[str, Any]:
    """Success by condition, failure reasons, time per phase and exits, from the per-flight results."""
    by: dict[str, dict[str, dict[str, float]]] = {}
    for key, edges in BINS.items():
        groups: dict[str, list[bool]] = collections.defaultdict(list)
        for f in flights:
            v = f.get("conditions", {}).get(key)
            if v is not None:
                groups[_bin_label(edges, abs(v))].append(bool(f["success"]))
        by[key] = {k: {"flights": len(v), "success_rate": round(sum(v) / len(v), 4)}
                   for k, v in sorted(groups.items(), key=lambda kv: float(kv[0].split("-")[0].lstrip(">=")))}
    reasons = collections.Counter(f"{f['phase']}: {f['reason']}" for f in flights if not f["success"])
    phases: dict[str, list[float]] = collections.defaultdict(list)
    for f in flights:
        for k, v in f.get("phase_durations_s", {}).items():
            phases[k].append(v)
    landed_inside = [f["scenario"] for f in flights if not f["success"] and f.get("phase") in
                     ("ENTER", "TURN", "ALIGN_EXIT", "EXIT", "RETRACE") and not f.get("passed_through")]
    return {
        "success_by_condition": by,
        "failure_reasons": dict(reasons.most_common()),
        "phase_time_s": {k: {"median": round(statistics.median(v), 3), "p90": round(_pct(v, 90), 3),
                             "max": round(max(v), 3)} for k, v in phases.items()},
        "exits": dict(collections.Counter(str(f.get("exit_by")) for f in flights)),
        "ended_inside": landed_inside,
    }


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    k = (len(s) - 1) * q / 100.0
    lo = math.floor(k)
    hi = min(len(s) - 1, lo + 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def write_report(report: dict[str, Any], out: Path) -> dict[str, Any]:
    """``report.json`` and ``report.png`` in ``out`` from a sweep's summary (``flights`` with
    ``conditions``); returns the summary part."""
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(report["flights"])
    head = {k: v for k, v in report.items() if k != "flights"}
    (out / "report.json").write_text(json.dumps({**head, **summary}, indent=2) + "\n")
    try:
        _plot(summary, report, out / "report.png")
    except Exception as exc:  # the plot is a convenience: never lose the sweep's numbers for it
        log.warning("sweep plot not written: %s", exc)
    return summary


def _plot(summary: dict[str, Any], report: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conds = [k for k, v in summary["success_by_condition"].items() if v]
    n = len(conds) + 1
    cols = 4
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
    for ax, key in zip(axes.flat, conds):
        bins = summary["success_by_condition"][key]
        labels = list(bins)
        ax.bar(range(len(labels)), [100 * bins[b]["success_rate"] for b in labels], color="tab:green")
        for i, b in enumerate(labels):
            ax.text(i, 2, str(bins[b]["flights"]), ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(labels)), labels, fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(f"success % by {key}", fontsize=9)
    ax = axes.flat[len(conds)]
    phases = report["flights"]
    names = [k for k in ("TAKEOFF", "SEARCH", "ALIGN", "ENTER", "TURN", "ALIGN_EXIT", "EXIT", "RETRACE", "LAND")
             if k in summary["phase_time_s"]]
    data = [[f["phase_durations_s"][k] for f in phases if k in f.get("phase_durations_s", {})] for k in names]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(names) + 1), [k[:6] for k in names], fontsize=7, rotation=45)
    ax.set_title("time per phase (s)", fontsize=9)
    for extra in list(axes.flat)[len(conds) + 1:]:
        extra.axis("off")
    fig.suptitle(f"{report['trials']} flights: success {100 * report['success_rate']:.1f} %, "
                 f"{report['collisions']} collisions, median {report['median_duration_s']:.1f} s", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
