"""``companion sim`` flights stopped by SIGINT/SIGTERM at random moments, in a subprocess, and their checks.

Used by tests/test_signal_flights.py and runnable on its own for the figures of issue 12:

    PYTHONPATH=. MUJOCO_GL=egl python tests/signal_flights.py --flights 20 --seed 2026

The moment is drawn per flight: the helper watches the flight's ``log.jsonl`` grow until the target phase
is under way (see :data:`TRIGGERS`), waits a random extra delay, and sends the signal.  Which phase the
signal really hit is read back from the log (the row of the interrupted action, or the last tick).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: Target phase -> (the log shows a row of this phase, then ``cond``; the extra random delay range in s).
#: Phase ``None``: the log file exists (the mission has started: the take-off is under way).  ``cond``:
#: ``"quiet"`` then no new row for :data:`QUIET_S` (an action is under way: the landing after EXIT's
#: ticks), ``None`` the row itself (the half turn is ticks of its own, flown by the mission).
TRIGGERS: dict[str, tuple[str | None, str | None, tuple[float, float]]] = {
    "TAKEOFF": (None, None, (0.0, 0.1)),
    "SEARCH": ("TAKEOFF", None, (0.0, 0.6)),
    "ALIGN": ("ALIGN", None, (0.0, 0.8)),
    "ENTER": ("ENTER", None, (0.0, 0.5)),
    "TURN": ("TURN", None, (0.0, 0.3)),
    "ALIGN_EXIT": ("ALIGN_EXIT", None, (0.0, 0.3)),
    "EXIT": ("EXIT", None, (0.0, 0.4)),
    "LAND": ("EXIT", "quiet", (0.0, 0.4)),
}
QUIET_S = 0.15
PHASES = list(TRIGGERS)

#: A start from which the entrance is out of view: the flight begins with a real SEARCH.
SEARCH_SCENARIO = """name = "search-start"
seed = 7
[start]
position_ned_m = [0.0, 0.0, -0.4]
yaw_rad = 0.9
"""


@dataclass
class SignalFlight:
    target: str
    signal_name: str
    scenario: str
    realtime: bool
    delay_s: float
    returncode: int
    stderr: str
    out: Path
    sent_utc_s: float | None

    @property
    def summary(self) -> dict[str, Any]:
        return json.loads((self.out / "summary.json").read_text())

    def rows(self) -> list[dict[str, Any]]:
        with (self.out / "log.jsonl").open(encoding="utf-8") as fh:
            return [json.loads(line) for line in fh if line.strip()]


def _read_rows(path: Path, state: dict[str, Any]) -> list[dict[str, Any]]:
    """New complete rows of a growing log (partial last lines are kept for the next read)."""
    if not path.exists():
        return []
    with path.open("rb") as fh:
        fh.seek(state.get("pos", 0))
        data = state.get("rest", b"") + fh.read()
        state["pos"] = fh.tell()
    lines = data.split(b"\n")
    state["rest"] = lines.pop()
    return [json.loads(line) for line in lines if line.strip()]


def fly_and_signal(tmp: Path, target: str, sig: signal.Signals, rng: random.Random, *, scenario: str = "paper-1",
                   realtime: bool = False, video: bool = True, deadline_s: float = 150.0) -> SignalFlight:
    """Start ``companion sim``, send ``sig`` once ``target`` is under way (plus a random delay), wait."""
    out = Path(tempfile.mkdtemp(prefix=f"{target.lower()}-{sig.name.lower()}-{Path(scenario).stem}"
                                f"{'-rt' if realtime else ''}-", dir=tmp))
    if target == "SEARCH":
        path = tmp / "search-start.toml"
        path.write_text(SEARCH_SCENARIO)
        scenario = str(path)
    cmd = [sys.executable, "-m", "companion", "sim", "--scenario", scenario, "--out", str(out), "--json"]
    cmd += ["--realtime"] if realtime else []
    cmd += [] if video else ["--no-video"]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    after, cond, (lo, hi) = TRIGGERS[target]
    delay = rng.uniform(lo, hi)
    proc = subprocess.Popen(cmd, cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sent = None
    try:
        log, state, t_end = out / "log.jsonl", {}, time.monotonic() + deadline_s
        seen_at = None  # when a row of the phase ``after`` (meeting ``cond``) was seen
        last_row_at = time.monotonic()
        while proc.poll() is None and time.monotonic() < t_end:
            if after is None and log.exists():
                break
            new = _read_rows(log, state) if after is not None else []
            now = time.monotonic()
            if new:
                last_row_at = now
            if seen_at is None and any(r["phase"] == after for r in new):
                seen_at = now
            if seen_at is not None and (cond != "quiet" or now - last_row_at >= QUIET_S):
                break
            time.sleep(0.005)
        time.sleep(delay)
        if proc.poll() is None:
            proc.send_signal(sig)
            sent = time.time()
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:  # bounded: never leave a flight running
            proc.kill()
            proc.wait(10)
    return SignalFlight(target, sig.name, scenario, realtime, delay, proc.returncode, stderr, out, sent)


def check(f: SignalFlight) -> dict[str, Any]:
    """Every requirement of issue 12 on one stopped flight; raises AssertionError naming the failed one."""
    import av

    assert f.sent_utc_s is not None, f"{f.out.name}: the flight ended before the signal"
    assert "Traceback" not in f.stderr, f.stderr
    sig = signal.Signals[f.signal_name]
    assert f.returncode == 128 + sig, (f.returncode, f.stderr[-500:])
    assert f"stopped by {f.signal_name}" in f.stderr.strip().splitlines()[-1], f.stderr[-300:]
    s = f.summary
    assert s["ended"] == "cancelled" and s["reason"] == f"stopped by {f.signal_name}", s
    assert s["signal"]["name"] == f.signal_name
    assert s["landed"] is True, s
    # Wall time from the kill to the handler: short, except while the event loop is held by a one-off
    # synchronous start-up step (the SITL renderer's first frame, the MCAP sink's import), reported.
    handled_after_s = s["signal"]["received_utc_s"] - f.sent_utc_s
    assert -0.05 < handled_after_s < 10.0, handled_after_s
    rows = f.rows()
    ticks = [r for r in rows if "safe_stop" not in r.get("action", {})]
    stop = [r for r in rows if "safe_stop" in r.get("action", {})]
    assert [r["phase"] for r in stop] == ["HOLD", "LAND"] and rows[-2:] == stop, rows[-3:]
    t_sig = s["signal"]["t_s"]
    gap_last_row = abs(rows[-1]["t_s"] - t_sig)
    assert gap_last_row < 0.5, (rows[-1]["t_s"], t_sig)
    # the last tick's row ends where its action (if any) ended: the log reaches the signal
    last = ticks[-1] if ticks else None
    gap_last_tick = None
    if last is not None:
        end = last["t_s"] + (last.get("action") or {}).get("took_s", 0.0)
        gap_last_tick = t_sig - end
        assert last["t_s"] <= t_sig + 1e-3 and abs(gap_last_tick) < 0.5, (last, t_sig)
    if last is None:
        hit = "TAKEOFF"
    elif last.get("interrupted") or last["phase"] == "LAND":
        hit = last["phase"]
    else:  # between ticks: the phase the controller was in
        hit = s["phase"]
    frames = 0
    with_frames = sum(1 for r in ticks if "frame_seq" in r)
    if with_frames or (f.out / "video.mp4").exists():  # stopped before the first frame: no video at all
        with av.open(str(f.out / "video.mp4")) as container:
            for _ in container.decode(video=0):
                frames += 1
    assert frames == with_frames, (frames, with_frames)
    return {"target": f.target, "hit": hit, "signal": f.signal_name, "scenario": Path(f.scenario).stem,
            "realtime": f.realtime, "delay_s": round(f.delay_s, 3), "exit_code": f.returncode,
            "signal_t_s": t_sig, "last_row_gap_s": round(gap_last_row, 4),
            "last_tick_gap_s": None if gap_last_tick is None else round(gap_last_tick, 4),
            "interrupted_action": bool(ticks and ticks[-1].get("interrupted")),
            "handled_after_s": round(handled_after_s, 4), "video_frames": frames, "landed": s["landed"],
            "collisions": s.get("collisions")}


def plan(n: int, seed: int) -> list[tuple[str, signal.Signals, str, bool]]:
    """``n`` flights: targets cycling over every phase, SIGINT/SIGTERM alternating, varied paper starts,
    every fifth in realtime mode."""
    rng = random.Random(seed)
    scenarios = ["paper-1", "paper-2", "paper-3", "paper-5", "paper-6"]
    out = []
    for i in range(n):
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        out.append((PHASES[i % len(PHASES)], sig, rng.choice(scenarios), i % 5 == 4))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flights", type=int, default=20)
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--tmp", type=Path, default=Path("/tmp/signal-flights"))
    args = p.parse_args()
    args.tmp.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    results, failures = [], 0
    for target, sig, scenario, realtime in plan(args.flights, args.seed):
        f = fly_and_signal(args.tmp, target, sig, rng, scenario=scenario, realtime=realtime)
        try:
            r = check(f)
        except AssertionError as exc:
            failures += 1
            r = {"target": target, "signal": sig.name, "scenario": scenario, "FAILED": str(exc)[:300]}
        results.append(r)
        print(json.dumps(r), flush=True)
    hits = sorted({r.get("hit") for r in results if "hit" in r})
    print(json.dumps({"flights": len(results), "failures": failures, "phases_hit": hits,
                      "max_last_row_gap_s": max((r["last_row_gap_s"] for r in results if "hit" in r), default=None),
                      "max_handled_after_s": max((r["handled_after_s"] for r in results if "hit" in r),
                                                 default=None)}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
